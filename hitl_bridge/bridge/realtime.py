"""The HITL scheduler: the plant in real time against a flight controller on a serial link.

There is no lockstep on NuttX (PROTOCOL.md): the controller stamps data with its own clock.
Step ``k`` is due at the absolute deadline ``start + k * dt`` (never "last + dt": no drift).
At its deadline the bridge sends tick ``k``'s HIL messages (``time_usec = k * dt_us``), then
advances the plant one step with the **latest** HIL_ACTUATOR_CONTROLS received (zero-order
hold; zeros before the first). In HITL ``flags`` is a bitmask of motor channels, not the
lockstep bit: it is kept raw and not interpreted; armed is mode bit 128.

Lateness: ``jitter = actual start - deadline`` is recorded for every step, in a histogram of
fixed size (:class:`LatenessHistogram`: exact count and maximum, p50/p99 to 1 us below 2 ms and
to 0.55 % above), so a run without an end holds the same memory on its first day as on its
hundredth; a step that starts more than one period late is a missed deadline (counted). A
late step is **caught up**, run at once, never dropped: every tick goes out, in order, with
its own sim time, and the schedule returns to the absolute grid afterwards.

While waiting for a deadline the bridge reads the link (actuator messages; everything else is
relayed to the ground stations, see :mod:`.forward`) and the ground stations (relayed to the
flight controller). Bad actuator values follow :class:`ChannelMap`'s policy; fields are
checked as in the lockstep bridge (:mod:`.validate`, ``summary()["bad_fields"]``: a bad
SET_MESSAGE_INTERVAL is answered MAV_RESULT_DENIED). A reopened port
(``epoch`` of the transport) zeroes the held command: a rebooted controller comes back
disarmed. The plant itself keeps running in real time (HITL has no epochs of sim time).
"""

from __future__ import annotations

import gc
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.forward import Forwarder
from hitl_bridge.bridge.lockstep import (
    HIL_IDS,
    BridgeCounters,
    HilSender,
    decode_checked,
    handle_set_message_interval,
    load_channel_map,
)
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.core.outputs import ChannelMap
from hitl_bridge.mavlink.hil import HIL_ACTUATOR_CONTROLS, MODE_FLAG_SAFETY_ARMED
from hitl_bridge.mavlink.mav import MavEndpoint, RawFrame, TlogWriter
from hitl_bridge.mavlink.transport import Transport, open_transport
from hitl_bridge.mavlink.validate import InputGuard
from hitl_bridge.sim.plant import Plant

log = logging.getLogger(__name__)

_ID_ACT = int(HIL_ACTUATOR_CONTROLS.id)
_ID_COMMAND_LONG = mavlink2.MAVLINK_MSG_ID_COMMAND_LONG


class LatenessHistogram:
    """Count, maximum and quantiles of a stream of lateness values (us, >= 0) in fixed memory.

    Bins are 1 us wide below :attr:`LINEAR_US` (2048 us: every value a healthy 250 Hz loop
    produces, at the resolution of the old per-step record), then :attr:`PER_OCTAVE` bins per
    doubling (each 0.54 % wide) for :attr:`OCTAVES` doublings (to 2.2e12 us, 25 days); above
    that one last bin. 5889 counters whatever the run's length, and no allocation per step.
    A quantile is the bin holding the ``ceil(q n)``-th smallest value (numpy's
    ``inverted_cdf``), reported at the bin's centre, never above the exact maximum.
    """

    LINEAR_US = 2048
    PER_OCTAVE = 128
    OCTAVES = 30

    def __init__(self) -> None:
        self.counts = [0] * (self.LINEAR_US + self.PER_OCTAVE * self.OCTAVES + 1)
        self.n = 0
        self.max_us = 0.0

    def add(self, value_us: float) -> None:
        v = value_us if value_us > 0.0 else 0.0  # NaN and negatives count as on time
        self.n += 1
        if v > self.max_us:
            self.max_us = v
        if v < self.LINEAR_US:
            i = int(v)
        else:
            i = self.LINEAR_US + int(math.log2(v / self.LINEAR_US) * self.PER_OCTAVE)
            i = min(i, len(self.counts) - 1)
        self.counts[i] += 1

    def _bin_centre(self, i: int) -> float:
        if i < self.LINEAR_US:
            return i + 0.5
        k = i - self.LINEAR_US
        return float(self.LINEAR_US * 2.0 ** ((k + 0.5) / self.PER_OCTAVE))

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (0 < q <= 1), us; 0 with no values."""
        if self.n == 0:
            return 0.0
        rank = max(1, math.ceil(q * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                return min(self._bin_centre(i), self.max_us)
        return self.max_us


@dataclass(slots=True)
class JitterStats:
    """Start-time lateness of the steps, microseconds (actual - deadline, >= 0 mostly)."""

    steps: int
    p50_us: float
    p99_us: float
    max_us: float
    missed_deadlines: int  #: steps that started more than one period late


class RealtimeBridge:
    """Plant in real time over ``link`` (``serial:///dev/ttyACM0?baud=921600`` or any URL /
    :class:`Transport`), with forwarding to ``gcs`` (module doc for the schedule).

    ``on_step(k)`` is called before step ``k`` runs (tests inject delays there). ``spin_s``:
    the last part of each wait is spent polling instead of sleeping in ``select`` (which
    wakes late by up to ~0.1 ms): lower jitter for ``spin_s / dt`` of one core (7.5 % at
    the default 0.3 ms and 250 Hz); 0 = never spin.
    """

    #: a start this late (s) is recorded in :attr:`stalls`
    STALL_S = 0.05
    MAX_STALLS = 20

    def __init__(self, plant: Plant, link: str | Transport, *,
                 channel_map: ChannelMap | None = None, gcs: Sequence[str | Transport] = (),
                 tlog: str | Path | TlogWriter | None = None,
                 on_step: Callable[[int], None] | None = None,
                 status_interval_s: float = 5.0, spin_s: float = 0.0003,
                 src_system: int = 1, src_component: int = 51) -> None:
        self.plant = plant
        self.spin_s = spin_s
        self.channel_map = channel_map if channel_map is not None else load_channel_map(plant)
        self.transport = open_transport(link) if isinstance(link, str) else link
        writer = TlogWriter(tlog) if isinstance(tlog, str | Path) else tlog
        self.ep = MavEndpoint(self.transport, src_system, src_component, tlog=writer)
        try:
            self.forwarder = Forwarder(gcs)
        except (OSError, ValueError):
            self.ep.close()
            raise
        self.counters = BridgeCounters()
        self.guard = InputGuard(f"hitl {self.transport.url}")
        self.sender = HilSender(self.ep, self.counters)
        self.on_step = on_step
        self.status_interval_s = status_interval_s
        self.dt_s = plant.dt_s
        self._inputs = ActuatorInputs.zeros()
        self._epoch = 0
        self.last_flags = 0
        self.armed = False
        self.lateness = LatenessHistogram()
        self.missed = 0
        #: the worst late starts, (seconds since the run started, ms late, ms the previous
        #: step spent sending, ms of its whole work), at most :attr:`MAX_STALLS` of them, each
        #: over :attr:`STALL_S`: when in the run the clock was lost and whether our own step
        #: (a blocked write) or the wait before this one (the process not running) lost it
        self.stalls: list[tuple[float, float, float, float]] = []
        self.wall_time_s = 0.0
        #: what the bridge acts on, by message id (the rest is relayed to the ground stations)
        self.handlers: dict[int, Callable[[RawFrame], None]] = {
            _ID_ACT: self._actuators, _ID_COMMAND_LONG: self._command_long}

    def _handle(self, f: RawFrame) -> None:
        handler = self.handlers.get(f.msg_id)
        if handler is not None:
            handler(f)
        elif f.msg_id in HIL_IDS:
            self.counters.unexpected_hil += 1
        else:
            self.counters.non_hil_in += 1
            self.forwarder.to_gcs(f)

    def _actuators(self, f: RawFrame) -> None:
        w = f.unpack()
        self.counters.actuator_in += 1
        self.last_flags = int(w[1])  # HITL: motor bitmask, not interpreted
        self.armed = bool(w[18] & MODE_FLAG_SAFETY_ARMED)
        self._inputs = decode_checked(self.channel_map, np.asarray(w[2:18], dtype=np.float64),
                                      self.armed, self.guard)

    def _command_long(self, f: RawFrame) -> None:
        self.counters.non_hil_in += 1
        if not handle_set_message_interval(self.ep, self.sender, f, self.guard):
            self.forwarder.to_gcs(f)

    def _pump(self, timeout_s: float) -> None:
        frames = self.ep.recv_frames(max(0.0, timeout_s))
        if self.transport.epoch != self._epoch:
            self._epoch = self.transport.epoch
            self.counters.epochs += 1
            if self.counters.epochs > 1:
                # the flight controller rebooted or the port was replugged: it comes back
                # disarmed, so the last command from before must not keep flying
                self._inputs = ActuatorInputs.zeros()
                self.channel_map.reset()
                log.warning("hitl: %s reconnected (epoch %d): inputs zeroed until the next "
                            "HIL_ACTUATOR_CONTROLS", self.transport.url, self.counters.epochs)
        for f in frames:
            self._handle(f)
        if self.forwarder.enabled:
            self.forwarder.poll(self.ep)

    def run(self, duration_s: float | None, *,
            stop: Callable[[], bool] | None = None) -> JitterStats:
        """Run ``duration_s`` of real time (rounded to whole steps; None: until ``stop()``)
        or until ``stop()``."""
        n = None if duration_s is None else round(duration_s / self.dt_s)
        warm_up_kernels(self.plant)
        # Everything allocated so far (modules, compiled kernels, configs: ~125k objects) goes
        # to the collector's permanent generation. A full collection over them takes ~26 ms
        # here (six missed deadlines at 250 Hz); the loop allocates little, so one comes about
        # once an hour of HITL, and with the freeze it scans only what the run allocated.
        gc.freeze()
        try:
            return self._run(n, self.dt_s, stop)
        finally:
            gc.unfreeze()

    def _run(self, n: int | None, dt: float, stop: Callable[[], bool] | None) -> JitterStats:
        start = time.monotonic()
        status_next = start + self.status_interval_s
        k = 0
        prev_send_s = prev_work_s = 0.0  # the previous step's send and whole work, for stalls
        while n is None or k < n:
            if stop is not None and stop():
                break
            deadline = start + k * dt
            now = time.monotonic()
            while now < deadline:
                remaining = deadline - now
                # select() wakes up to ~0.1 ms late: sleep in it until spin_s before the
                # deadline, then poll
                self._pump(remaining - self.spin_s if remaining > self.spin_s else 0.0)
                now = time.monotonic()
            # a late step is run now, not dropped; pending input is still read first
            self._pump(0.0)
            if self.on_step is not None:
                self.on_step(k)
            t_start = time.monotonic()
            late = t_start - deadline
            self.lateness.add(late * 1e6)
            if late > dt:
                self.missed += 1
                if late > self.STALL_S:
                    self._record_stall(deadline - start, late, prev_send_s, prev_work_s)
            self.sender.send_tick(self.plant)
            t_sent = time.monotonic()
            self.plant.step(self._inputs)
            prev_send_s = t_sent - t_start
            prev_work_s = time.monotonic() - t_start
            self.counters.steps += 1
            k += 1
            if now >= status_next:
                status_next = now + self.status_interval_s
                self._status(k, now - start)
        self.wall_time_s = time.monotonic() - start
        return self.jitter_stats()

    def _record_stall(self, at_s: float, late_s: float, prev_send_s: float,
                      prev_work_s: float) -> None:
        stalls = self.stalls
        stalls.append((round(at_s, 3), round(late_s * 1e3, 1), round(prev_send_s * 1e3, 1),
                       round(prev_work_s * 1e3, 1)))
        if len(stalls) > self.MAX_STALLS:  # keep the worst ones, in time order
            stalls.remove(min(stalls, key=lambda s: s[1]))

    def jitter_stats(self) -> JitterStats:
        h = self.lateness
        return JitterStats(h.n, h.quantile(0.50), h.quantile(0.99), h.max_us, self.missed)

    def _status(self, k: int, wall_s: float) -> None:
        lc = self.transport.counters
        log.info("hitl: sim %.1f s, %.2fx real time, HIL_SENSOR %d out, actuators %d in, "
                 "missed deadlines %d, dropped %d, bad frames %d, forwarded %d/%d",
                 self.plant.time_us * 1e-6, k * self.dt_s / max(wall_s, 1e-9),
                 self.counters.sensor_out, self.counters.actuator_in, self.missed, lc.dropped,
                 lc.bad_crc + lc.unknown_ids, self.forwarder.counters.to_gcs,
                 self.forwarder.counters.from_gcs)

    def summary(self) -> dict[str, Any]:
        js = self.jitter_stats()
        return {
            "sim_time_s": self.plant.time_us * 1e-6, "wall_time_s": self.wall_time_s,
            "bridge": self.counters.as_dict(), "link": self.transport.counters.as_dict(),
            "forward": self.forwarder.counters.as_dict(),
            "bad_fields": self.guard.as_dict(),
            "jitter_us_p50": js.p50_us, "jitter_us_p99": js.p99_us, "jitter_us_max": js.max_us,
            "missed_deadlines": js.missed_deadlines,
            "stalls": [{"at_s": at, "late_ms": ms, "prev_send_ms": send, "prev_step_ms": work}
                       for at, ms, send, work in self.stalls],
        }

    def summary_line(self) -> str:
        s = self.summary()
        return (f"hitl: sim {s['sim_time_s']:.2f} s, {s['bridge']['steps']} steps, jitter p50 "
                f"{s['jitter_us_p50']:.0f} us p99 {s['jitter_us_p99']:.0f} us, missed "
                f"{s['missed_deadlines']}, actuators in {s['bridge']['actuator_in']}, forwarded "
                f"{s['forward']['to_gcs']} out / {s['forward']['from_gcs']} in, dropped "
                f"{s['link']['dropped']}")

    def close(self) -> None:
        self.ep.close()
        self.forwarder.close()


def warm_up_kernels(plant: Plant) -> None:
    """Load (or, on a cold numba cache, compile) every kernel a real-time step calls, on a
    throwaway plant and endpoint, before the clock starts: a first step that compiled for
    tens of seconds would put every deadline after it behind (measured: all 2,500 steps of a
    10 s run late by 30 s on a cold cache)."""
    from hitl_bridge.mavlink.transport import memory_pair

    spare = Plant(plant.vehicle, plant.sim, np.random.default_rng(0))
    spare.reset(on_ground=True)
    a, b = memory_pair(f"warm-up-{id(spare)}", max_bytes=1 << 20, threaded=False)
    ep = MavEndpoint(a, 1, 51)
    try:
        sender = HilSender(ep, BridgeCounters())
        for _ in range(3):
            spare.sample_sensors()
            sender.send_tick(spare)
            spare.step(ActuatorInputs.zeros())
    finally:
        ep.close()
        b.close()
