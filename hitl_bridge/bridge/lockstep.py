"""The SITL bridge (plant side of PX4's simulator_mavlink protocol), in lockstep.

Per tick ``k`` of an epoch the bridge sends HIL_GPS (when the GPS produced a sample),
HIL_STATE_QUATERNION (at the interval the autopilot asked for), BATTERY_STATUS of the plant's
pack every 0.2 s of sim time (the stand-in shows it; PX4 SITL ignores it) and then HIL_SENSOR with
``id = 0``, PX4's clock, ``time_usec = k * dt_us`` (integer time; sensor last, so a peer that
steps on HIL_SENSOR has the tick's GPS and truth already). The three go out in one write.

Schedule (PROTOCOL.md):

* **Before the first HIL_ACTUATOR_CONTROLS** of an epoch the plant runs with zero inputs at
  wall-clock rate (``dt / prelock_speed`` per tick): PX4 boots on those sensors and marks them
  stale if they come faster. ``prelock_speed=0`` ("hold") instead holds tick 0 until the peer
  answers it, and the hello until its first frame: the lock tick is then 0 by protocol, whatever
  the peer's start-up time (the stand-in answers every HIL_SENSOR; PX4 needs paced sensors to
  boot and cannot be held).
* **After it** ("locked"): exactly one plant step per HIL_ACTUATOR_CONTROLS, then the next
  tick is sent at once (``speed_factor=None``) or at ``speed_factor`` x real time (absolute
  deadlines from the lock, no drift).

Policies, stated once:

* **Waits.** Every call is bounded by its ``timeout_s`` argument. A locked wait for the
  actuator message longer than ``timeout_s`` is warned once per epoch, counted
  (``counters.timeouts``) and continued: the plant stays paused at the tick, and the same
  HIL_SENSOR is **not resent**. PX4 talks TCP, so a frame is never lost; a timeout means a slow
  peer (debugger, loaded CPU) or a dead one. A resend would hand PX4 a repeated ``time_usec``
  and draw a second actuator message for one tick, breaking "one step per actuator message". A
  dead peer shows up as a disconnect.
* **Disconnect.** The plant stays paused; the next connection (``tcpin`` accepts it; a new
  client also replaces a stale one) starts a **new epoch**: tick 0, the plant re-initialised by
  ``reset`` (default: at rest on the ground at home), the channel map's held values and the
  HIL_STATE_QUATERNION interval forgotten. A restarted PX4 boots at its time 0 and expects
  time from its boot, on the ground, disarmed; continuing the old flight would feed it a
  vehicle in mid-air and a time it cannot reach. Epochs are counted (``counters.epochs``).
* **Hello.** After a connection the bridge waits up to ``hello_timeout_s`` for the peer's
  first frame (PX4 and the stand-in send HEARTBEAT and SET_MESSAGE_INTERVAL on connect) before
  tick 0, so that the HIL_STATE_QUATERNION interval holds from tick 0 whatever the timing (the
  determinism of the two-process run depends on it).
* **Bad actuator values** go through :meth:`ChannelMap.decode_actuators` (clamped, or the last
  valid value held; counted; logged once per channel). An actuator message that arrives when
  none is awaited is counted (``actuator_unexpected``) and ignored; one whose ``time_usec``
  is not the tick's is counted (``actuator_time_mismatch``) and used.
* **Noise** on the link (garbage, bad CRC, unknown ids) is counted by the framer and skipped.
* Non-HIL frames from the autopilot are counted and relayed to the ground stations (see
  :mod:`.forward`); COMMAND_LONG SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION is consumed and
  acknowledged.
* **Field checks** (:mod:`.validate`): what the bridge acts on (:attr:`SimBridge.handlers`)
  is checked first; SET_MESSAGE_INTERVAL with a param1 that is not an integer message id or a
  param2 outside -1..:data:`MAX_INTERVAL_US` is answered MAV_RESULT_DENIED; an actuator message
  with a non-finite value on a channel in use follows the channel map's policy above. Each
  refusal is counted (``summary()["bad_fields"]``, by message and field) and logged,
  rate-limited; none raises.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.forward import Forwarder
from hitl_bridge.core import config
from hitl_bridge.core.measurements import F64, ActuatorInputs, SensorFrame
from hitl_bridge.core.outputs import ChannelMap, OutputMapConfig
from hitl_bridge.core.paths import DEFAULT_OUTPUTS, resolve_config
from hitl_bridge.mavlink.battery_link import (
    BATTERY_INTERVAL_US,
    encode_battery_status,
    plant_battery_frame,
)
from hitl_bridge.mavlink.hil import (
    ACTUATOR_PAYLOAD_LEN,
    HIL_ACTUATOR_CONTROLS,
    HIL_GPS,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    LOCKSTEP_FLAG,
    MODE_FLAG_SAFETY_ARMED,
    N_CONTROLS,
    HilSensorEncoder,
    encode_hil_gps,
    encode_hil_state_quaternion,
    hil_gps_frame,
    hil_state_quaternion_frame,
    parse_hil_actuator_controls,
    read_actuator_kernel,
)
from hitl_bridge.mavlink.mav import (
    MavEndpoint,
    RawFrame,
    TlogWriter,
    endpoint,
)
from hitl_bridge.mavlink.transport import Transport, open_transport
from hitl_bridge.mavlink.validate import LOG_INTERVAL_S, BadField, InputGuard, in_range, int_in
from hitl_bridge.mavlink.wire import CRC_EXTRA, N_META
from hitl_bridge.sim.plant import Plant

log = logging.getLogger(__name__)

#: HIL_STATE_QUATERNION interval when SET_MESSAGE_INTERVAL asks for "default" (param2 = 0):
#: the 200 Hz PX4 itself asks for
DEFAULT_STATE_INTERVAL_US = 5000
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL

_ID_SENSOR = int(HIL_SENSOR.id)
_ID_GPS = int(HIL_GPS.id)
_ID_STATE = int(HIL_STATE_QUATERNION.id)
_ID_ACT = int(HIL_ACTUATOR_CONTROLS.id)
_ID_HEARTBEAT = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
_ID_COMMAND_LONG = mavlink2.MAVLINK_MSG_ID_COMMAND_LONG
HIL_IDS = frozenset({_ID_SENSOR, _ID_GPS, _ID_STATE, _ID_ACT,
                      mavlink2.MAVLINK_MSG_ID_HIL_CONTROLS})
_ARMED = MODE_FLAG_SAFETY_ARMED


def load_channel_map(plant: Plant, path: str | Path = DEFAULT_OUTPUTS) -> ChannelMap:
    """The output map at ``path`` (``kind: outputs``) for the plant's vehicle."""
    return ChannelMap(config.load(resolve_config(path), OutputMapConfig), plant.vehicle)


def reset_on_ground(plant: Plant) -> None:
    """Default epoch start: at rest on the ground at home, time 0."""
    plant.reset(on_ground=True)


@dataclass(slots=True)
class BridgeCounters:
    """What the bridge did, over all epochs (link byte/frame counters are the transport's)."""

    epochs: int = 0  #: connections served (each one a new time epoch)
    disconnects: int = 0
    steps: int = 0  #: plant steps, all epochs
    prelock_steps: int = 0  #: of which before the first actuator message of their epoch
    sensor_out: int = 0
    gps_out: int = 0
    state_out: int = 0
    battery_out: int = 0  #: BATTERY_STATUS of the plant's pack (5 Hz sim time)
    actuator_in: int = 0
    actuator_unexpected: int = 0
    actuator_time_mismatch: int = 0
    lockstep_flag_missing: int = 0  #: SITL actuator messages without the LOCKSTEP flag
    non_hil_in: int = 0  #: frames from the autopilot that are not HIL traffic
    unexpected_hil: int = 0  #: HIL_SENSOR/GPS/STATE/CONTROLS from the peer (ignored)
    timeouts: int = 0  #: locked waits for the actuator message that ran past timeout_s
    #: reads that were the awaited HIL_ACTUATOR_CONTROLS alone, taken by one compiled call
    fast_reads: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class HilSender:
    """Encodes and sends one tick's HIL messages (GPS, truth at its interval, sensor last) in
    one write; holds the HIL_STATE_QUATERNION interval (None = not sent) and its schedule."""

    def __init__(self, ep: MavEndpoint, counters: BridgeCounters) -> None:
        self.ep = ep
        self.counters = counters
        self._interval_log_next = 0.0
        self.reset()

    def reset(self) -> None:
        self.encoder = HilSensorEncoder(0)
        self.state_interval_us: int | None = None
        self._state_next_us = 0
        self._interval_pending = True

    def set_state_interval(self, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL semantics: > 0 microseconds, 0 default, -1 (< 0) stop."""
        if interval_us < 0:
            self.state_interval_us = None
        else:
            self.state_interval_us = int(interval_us) if interval_us > 0 else \
                DEFAULT_STATE_INTERVAL_US
        self._interval_pending = True
        # a flood of (valid) requests must not flood the log: changes at most once per
        # LOG_INTERVAL_S at INFO, the rest at DEBUG
        now = time.monotonic()
        level = logging.INFO if now >= self._interval_log_next else logging.DEBUG
        if level == logging.INFO:
            self._interval_log_next = now + LOG_INTERVAL_S
        log.log(level, "HIL_STATE_QUATERNION interval: %s", "off"
                if self.state_interval_us is None else f"{self.state_interval_us} us")

    def send_tick(self, plant: Plant) -> None:
        """Sample the plant's sensors at its current tick and send them: the messages packed
        and framed by compiled calls into the endpoint's buffer (the usual tick's truth and
        sensor by one), all in one write (on a signing link, pymavlink's packing instead: the
        same messages)."""
        frame = plant.sample_sensors()
        t = plant.time_us
        ep = self.ep
        c = self.counters
        gps = frame.gps
        state = False
        interval = self.state_interval_us
        if interval is not None:
            if self._interval_pending:
                self._state_next_us = t
                self._interval_pending = False
            if t >= self._state_next_us:
                state = True
                # average rate = the interval asked for, on the tick grid; never a burst
                nxt = self._state_next_us + interval
                self._state_next_us = nxt if nxt > t else t + interval
        battery = t % BATTERY_INTERVAL_US == 0  # the plant's pack, 5 Hz on the sim clock
        if not ep.fast:
            self._send_reference(plant, frame, state, battery)
        else:
            buf = ep.txbuf
            seq = ep.take_seq((gps is not None) + state + battery + 1)
            sysid, compid = ep.mav.srcSystem, ep.mav.srcComponent
            ends: list[int] = []
            off = 0
            if gps is not None:
                off = hil_gps_frame(gps, buf, off, seq, sysid, compid)
                seq += 1
                ends.append(off)
            # the usual tick: the truth (at its interval) and the sensor by one compiled call
            both = None if battery else self.encoder.frames_into(
                frame, buf, off, seq, sysid, compid, plant.truth_snapshot() if state else None, t)
            if both is not None:
                if state:
                    ends.append(both[0])
                off = both[1]
            else:  # the battery between the two, or a value the compiled call refused: frame
                # by frame (the references raise naming what cannot be sent, or send it)
                if state:
                    off = hil_state_quaternion_frame(plant.truth_snapshot(), plant.truth(), buf,
                                                     off, seq, sysid, compid)
                    seq += 1
                    ends.append(off)
                if battery:
                    off = plant_battery_frame(plant, buf, off, seq, sysid, compid)
                    seq += 1
                    ends.append(off)
                off = self.encoder.frame_into(frame, buf, off, seq, sysid, compid)
            ends.append(off)
            ep.send_built(ends)
        c.gps_out += gps is not None
        c.state_out += state
        c.battery_out += battery
        c.sensor_out += 1

    def _send_reference(self, plant: Plant, frame: SensorFrame, state: bool,
                        battery: bool) -> None:
        """:meth:`send_tick` through pymavlink's message objects (a signed link)."""
        ep = self.ep
        msgs = []
        if frame.gps is not None:
            msgs.append(encode_hil_gps(frame.gps))
        if state:
            msgs.append(encode_hil_state_quaternion(plant.truth()))
        if battery:
            b = plant.battery
            msgs.append(encode_battery_status(b.voltage_v, b.current_a, b.consumed_mah,
                                              b.remaining, b.p.cells))
        msgs.append(self.encoder.encode(frame))
        parts = [ep.pack(m) for m in msgs]
        ep.transport.send(b"".join(parts))
        ep.counters.frames_out += len(parts)
        if ep.tlog is not None:
            for p in parts:
                ep.tlog.write(p)


_SMI = "COMMAND_LONG(SET_MESSAGE_INTERVAL)"
#: the largest interval MESSAGE_INTERVAL can report back (its interval_us is an int32)
MAX_INTERVAL_US = 2**31 - 1


def handle_set_message_interval(ep: MavEndpoint, sender: HilSender, frame: RawFrame,
                                guard: InputGuard) -> bool:
    """If ``frame`` is a COMMAND_LONG SET_MESSAGE_INTERVAL, apply it (HIL_STATE_QUATERNION is
    the only message whose rate we set), answer COMMAND_ACK and return True. param1 must be an
    integer message id, param2 an interval in -1..:data:`MAX_INTERVAL_US` us: anything else is
    answered MAV_RESULT_DENIED and refused through ``guard`` (counted, logged)."""
    if frame.msg_id != _ID_COMMAND_LONG:
        return False
    msg = ep.decode(frame)
    if msg.command != MAV_CMD_SET_MESSAGE_INTERVAL:
        return False
    try:
        mid = int_in(_SMI, "param1", msg.param1, 0, 2**24 - 1)
        interval_us = in_range(_SMI, "param2", msg.param2, -1.0, MAX_INTERVAL_US)
    except BadField as exc:
        guard.refuse(exc)
        result = mavlink2.MAV_RESULT_DENIED
    else:
        if mid == _ID_STATE:
            sender.set_state_interval(interval_us)
            result = mavlink2.MAV_RESULT_ACCEPTED
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
    ep.send(mavlink2.MAVLink_command_ack_message(MAV_CMD_SET_MESSAGE_INTERVAL, result, 0, 0,
                                                 frame.sysid, frame.compid))
    return True


def decode_checked(channel_map: ChannelMap, controls: F64, armed: bool,
                   guard: InputGuard) -> ActuatorInputs:
    """:meth:`ChannelMap.decode_actuators` (its policy: a non-finite value holds the channel's
    last valid one, an out-of-range one is clamped, both counted there), and a frame with a
    non-finite value on a channel in use refused through ``guard`` as well (counted once per
    frame, with the other bad fields of every link)."""
    before = channel_map.counters.nonfinite
    u = channel_map.decode_actuators(controls, armed)
    if channel_map.counters.nonfinite != before:
        bad = next(float(c) for c in controls if not np.isfinite(c))
        guard.refuse(BadField("HIL_ACTUATOR_CONTROLS", "controls", bad,
                              "not finite (channel held at its last valid value)"))
    return u


_IDLE, _HELLO, _RUN = range(3)
_NOT_STOCK = object()  #: matches no handler


class SimBridge:
    """Plant <-> autopilot in lockstep over one link (module doc: schedule and policies).

    ``link``: a URL (``tcpin://127.0.0.1:4560`` for PX4 SITL, ``memory://name``) or an open
    :class:`Transport` (owned by the bridge from then on). ``speed_factor``: None = as fast as
    the autopilot answers once locked, else that multiple of real time. ``prelock_speed``:
    pacing before the lock as a multiple of real time (1 = PX4's requirement; tests slow it
    to make the lock tick independent of process start-up time; 0 = hold tick 0 until the
    autopilot answers it, which the stand-in does and PX4 does not). ``gcs``: ground-station URLs
    or transports for forwarding. ``tlog``: a path or :class:`TlogWriter` (every frame both
    ways). ``reset(plant)`` starts each epoch (default :func:`reset_on_ground`).
    ``on_lock(bridge)`` is called once per epoch at the first actuator message.

    Raises ``ValueError`` for a bad URL or non-positive factor, ``OSError`` if the OS refuses.
    """

    def __init__(self, plant: Plant, link: str | Transport, *,
                 channel_map: ChannelMap | None = None, speed_factor: float | None = None,
                 prelock_speed: float = 1.0, timeout_s: float = 1.0,
                 hello_timeout_s: float = 0.5, tlog: str | Path | TlogWriter | None = None,
                 gcs: Sequence[str | Transport] = (),
                 reset: Callable[[Plant], None] = reset_on_ground,
                 on_lock: Callable[[SimBridge], None] | None = None,
                 status_interval_s: float = 5.0, src_system: int = 1,
                 src_component: int = 51) -> None:
        if speed_factor is not None and not speed_factor > 0:
            raise ValueError(f"speed_factor must be > 0 or None, got {speed_factor!r}")
        if not prelock_speed >= 0 or prelock_speed == float("inf"):
            raise ValueError(f"prelock_speed must be finite and >= 0, got {prelock_speed!r}")
        if not timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {timeout_s!r}")
        self.plant = plant
        self.channel_map = channel_map if channel_map is not None else load_channel_map(plant)
        self.transport = open_transport(link) if isinstance(link, str) else link
        writer = TlogWriter(tlog) if isinstance(tlog, str | Path) else tlog
        self.ep = endpoint(self.transport, src_system, src_component, writer)
        try:
            self.forwarder = Forwarder(gcs)
        except (OSError, ValueError):
            self.ep.close()
            raise
        self.speed_factor = speed_factor
        self.prelock_speed = prelock_speed
        #: hold tick 0 (and the hello) until the peer answers: no pre-lock steps by protocol
        self.prelock_hold = prelock_speed == 0
        self.timeout_s = timeout_s
        self.hello_timeout_s = hello_timeout_s
        self.reset_plant = reset
        self.on_lock = on_lock
        self.status_interval_s = status_interval_s
        self.counters = BridgeCounters()
        self.guard = InputGuard(f"sitl {self.transport.url}")
        self.sender = HilSender(self.ep, self.counters)
        #: what the bridge acts on, by message id (the rest is relayed or counted): the fuzz
        #: test sends extreme values of every field of each of these
        self.handlers: dict[int, Callable[[RawFrame, float], int]] = {
            _ID_ACT: self._actuators, _ID_HEARTBEAT: self._heartbeat,
            _ID_COMMAND_LONG: self._command_long}
        #: the actuator handler :attr:`handlers` holds while the compiled read may stand in
        #: for it (one that matches nothing if a subclass overrides :meth:`_actuators`)
        self._stock_act_handler: object = (self.handlers[_ID_ACT] if getattr(
            self.handlers[_ID_ACT], "__func__", None) is SimBridge._actuators else _NOT_STOCK)
        #: take a read that is the awaited actuator message alone by one compiled call
        #: (:data:`~hitl_bridge.mavlink.hil.read_actuator_kernel`); False: the framer and
        #: :attr:`handlers` for every read (tests compare the two)
        self.fast_read = True
        #: the compiled actuator reader's buffers
        self._meta = np.zeros((1, N_META), dtype=np.int64)
        self._act_payload = np.zeros(ACTUATOR_PAYLOAD_LEN, dtype=np.uint8)
        self._act_controls = np.empty(N_CONTROLS)
        self.dt_us = plant.dt_us
        self.dt_s = plant.dt_s
        #: SHA-256 over every HIL_ACTUATOR_CONTROLS payload applied (the actuator stream)
        self.actuator_hash = hashlib.sha256()
        #: the controls of the last HIL_ACTUATOR_CONTROLS applied (the compiled reader's
        #: buffer when it read them: the next read overwrites it, copy what you keep)
        self.last_controls: F64 = np.zeros(N_CONTROLS)
        self._seen_epoch = 0
        self._phase = _IDLE
        self._awaiting = False
        self.locked = False
        self._send_at = 0.0
        self._hello_deadline = 0.0
        self._epoch_wall0 = 0.0
        self._pace_wall0 = 0.0
        self._pace_tick0 = 0
        self._wait_deadline = 0.0
        self._warned_timeout = False
        self._hb_logged = False
        self._status_next = time.monotonic() + status_interval_s
        self._status_prev: tuple[float, int, int, int] | None = None
        self.wall_start = time.monotonic()

    # ------------------------------------------------------------------ epochs
    @property
    def epoch(self) -> int:
        return self.counters.epochs

    @property
    def sim_time_s(self) -> float:
        return self.plant.time_us * 1e-6

    def _new_epoch(self, now: float) -> None:
        self.counters.epochs += 1
        self.reset_plant(self.plant)
        self.channel_map.reset()
        self.sender.reset()
        self._phase = _HELLO
        self._hello_deadline = (float("inf") if self.prelock_hold
                                else now + self.hello_timeout_s)
        self._awaiting = False
        self.locked = False
        self._warned_timeout = False
        self._hb_logged = False
        log.info("sitl: %s: peer connected, epoch %d starts at tick 0", self.transport.url,
                 self.counters.epochs)

    def _lost(self) -> None:
        self.counters.disconnects += 1
        self._phase = _IDLE
        self._awaiting = False
        log.warning("sitl: peer gone at sim %.3f s (epoch %d); plant paused, waiting for the "
                    "next connection", self.sim_time_s, self.counters.epochs)

    def _start_run(self, now: float) -> None:
        self._phase = _RUN
        self._epoch_wall0 = now
        self._send_at = now

    # ------------------------------------------------------------------ the loop
    def service(self, timeout_s: float) -> int:
        """One pass of the scheduler, waiting at most ``timeout_s`` s for input (0: poll).
        Returns the number of plant steps taken (0 or 1, rarely 2)."""
        if self._phase == _RUN and self._awaiting and self.locked:
            return self._service_locked(timeout_s)
        now = time.monotonic()
        if self._phase == _RUN and not self._awaiting and now >= self._send_at:
            self._send(now)
        wait = timeout_s
        if self._phase == _HELLO:
            wait = min(wait, self._hello_deadline - now)
        elif self._phase == _RUN:
            if self._awaiting:
                deadline = self._wait_deadline if self.locked else self._prelock_deadline()
                wait = min(wait, deadline - now)
            else:
                wait = min(wait, self._send_at - now)
        data = self.ep.recv_data(max(0.0, wait))
        return self._after_recv(data, time.monotonic(), True)

    def _service_locked(self, timeout_s: float) -> int:
        """:meth:`service` while locked and awaiting the answer (the usual pass, every tick):
        the same steps, the awaited HIL_ACTUATOR_CONTROLS alone in its read taken by one
        compiled call and the next tick sent, without the scheduler's other branches."""
        ep = self.ep
        if timeout_s > 0:
            wait = min(timeout_s, self._wait_deadline - time.monotonic())
            data = ep.recv_data(wait if wait > 0.0 else 0.0)
        else:
            data = ep.recv_data(0.0)
        now = time.monotonic()
        tr = self.transport
        if not (data and tr.epoch == self._seen_epoch and tr.connected and self._reader_ok()):
            return self._after_recv(data, now, True)
        ok, t, flags, mode = read_actuator_kernel(data, CRC_EXTRA, self._meta,
                                                  self._act_payload, self._act_controls)
        if ok < 0:
            return self._after_recv(data, now, False)
        steps = self._took_actuators(data, int(t), int(flags), int(mode), now)
        self._send_due_and_report(now)
        return steps

    def _after_recv(self, data: bytes, now: float, fast: bool) -> int:
        """:meth:`service` after its read (``data``, at ``now``); ``fast``: the compiled reader
        may take the read (False: it refused it already)."""
        steps = 0
        ep = self.ep
        tr = self.transport
        if tr.epoch != self._seen_epoch:
            self._seen_epoch = tr.epoch
            self._new_epoch(now)
        elif self._phase != _IDLE and not tr.connected:
            if data:
                ep.frames_of(data)  # counted and logged, not acted on
            self._lost()
            return 0
        got = False
        if data:
            # the awaited answer alone in its read: one compiled call (else the framer)
            ok = -1
            if fast and self._awaiting and self._phase == _RUN and self._reader_ok():
                ok, t, flags, mode = read_actuator_kernel(data, CRC_EXTRA, self._meta,
                                                          self._act_payload, self._act_controls)
            if ok >= 0:
                got = True
                steps += self._took_actuators(data, int(t), int(flags), int(mode), now)
            else:
                for f in ep.frames_of(data):
                    got = True
                    steps += self._handle(f, now)
        if self._phase == _HELLO and (got or now >= self._hello_deadline):
            self._start_run(now)
        if self._phase == _RUN:
            if self._awaiting:
                if not self.locked and not self.prelock_hold:
                    if now >= self._prelock_deadline():
                        self._step(ActuatorInputs.zeros())
                        self.counters.prelock_steps += 1
                        steps += 1
                        self._send_at = now
                elif now >= self._wait_deadline:
                    self.counters.timeouts += 1
                    self._wait_deadline = now + self.timeout_s
                    if not self._warned_timeout:
                        self._warned_timeout = True
                        log.warning("sitl: no HIL_ACTUATOR_CONTROLS for %.3g s at sim %.3f s: "
                                    "plant paused, waiting (not resending; further timeouts "
                                    "are only counted)", self.timeout_s, self.sim_time_s)
        self._send_due_and_report(now)
        return steps

    def _reader_ok(self) -> bool:
        """Whether the compiled reader may take a read: it is on, no partial frame is held,
        and the actuator handler is this class's own."""
        return (self.fast_read and self.ep.framer.idle
                and self.handlers.get(_ID_ACT) is self._stock_act_handler)

    def _send_due_and_report(self, now: float) -> None:
        """The end of every pass: the next tick sent if it is due, the ground stations
        served, the status line at its interval."""
        if self._phase == _RUN and not self._awaiting and now >= self._send_at:
            self._send(now)
        if self.forwarder.enabled:
            self.forwarder.poll(self.ep, now)
        if now >= self._status_next:
            self._status(now)

    def _took_actuators(self, data: bytes, t: int, flags: int, mode: int, now: float) -> int:
        """The compiled reader took ``data``, the awaited HIL_ACTUATOR_CONTROLS alone (its
        fields parsed into the reader's buffers): counted, logged, applied."""
        self.ep.took_frames(data, self._meta, 1)
        c = self.counters
        c.fast_reads += 1
        c.actuator_in += 1
        self._actuator_arrived(mode)
        return self._apply_actuators(self._act_controls, t, flags, mode,
                                     self._act_payload.data, now)

    def _prelock_deadline(self) -> float:
        if self.prelock_hold:
            return self._wait_deadline  # no pre-lock steps: a late answer is a timeout
        return self._epoch_wall0 + (self.plant.tick + 1) * self.dt_s / self.prelock_speed

    def _send(self, now: float) -> None:
        self.sender.send_tick(self.plant)
        self._awaiting = True
        self._wait_deadline = now + self.timeout_s

    def _step(self, u: ActuatorInputs) -> None:
        self.plant.step(u)
        self._awaiting = False
        self.counters.steps += 1

    def _handle(self, f: RawFrame, now: float) -> int:
        mid = f.msg_id
        handler = self.handlers.get(mid)
        if handler is not None:
            return handler(f, now)
        if mid in HIL_IDS:
            self.counters.unexpected_hil += 1  # simulator-side HIL traffic from the peer
            return 0
        self.counters.non_hil_in += 1
        self.forwarder.to_gcs(f)
        return 0

    def _heartbeat(self, f: RawFrame, now: float) -> int:
        self.counters.non_hil_in += 1
        if not self._hb_logged:
            self._hb_logged = True
            hb = self.ep.decode(f)
            log.info("sitl: autopilot heartbeat sysid %d compid %d (autopilot %d, type %d)",
                     f.sysid, f.compid, hb.autopilot, hb.type)
        self.forwarder.to_gcs(f)
        return 0

    def _command_long(self, f: RawFrame, now: float) -> int:
        self.counters.non_hil_in += 1
        if not handle_set_message_interval(self.ep, self.sender, f, self.guard):
            self.forwarder.to_gcs(f)  # commands for the ground station's side
        return 0

    def _actuator_arrived(self, mode: int) -> None:
        """Called for every HIL_ACTUATOR_CONTROLS received, awaited or not, with its mode
        byte, whichever read path took it: a subclass's hook (``hitl-bridge sitl``'s
        :class:`~hitl_bridge.bridge.sitl_run.RecordingBridge` keeps the armed state there).
        Override this, not :meth:`_actuators`: an overridden handler turns the compiled
        read path off."""

    def _actuators(self, f: RawFrame, now: float) -> int:
        c = self.counters
        c.actuator_in += 1
        self._actuator_arrived(f.payload[80])  # the mode: the payload's last byte
        if self._phase != _RUN or not self._awaiting:
            c.actuator_unexpected += 1
            return 0
        payload = f.payload
        controls = np.empty(N_CONTROLS)
        time_us, flags, mode = parse_hil_actuator_controls(payload, controls)
        return self._apply_actuators(controls, time_us, flags, mode, payload, now)

    def _apply_actuators(self, controls: F64, time_us: int, flags: int, mode: int,
                         payload: bytes | memoryview, now: float) -> int:
        """The awaited HIL_ACTUATOR_CONTROLS, parsed (``payload``: its full 81 bytes): one
        plant step, and the next tick scheduled."""
        c = self.counters
        if time_us != self.plant.time_us:
            c.actuator_time_mismatch += 1
        if not flags & LOCKSTEP_FLAG:
            c.lockstep_flag_missing += 1
        self.last_controls = controls
        self.actuator_hash.update(payload)
        u = decode_checked(self.channel_map, controls, bool(mode & _ARMED), self.guard)
        self._step(u)
        if not self.locked:
            self.locked = True
            self._pace_wall0 = now
            self._pace_tick0 = self.plant.tick
            log.info("sitl: first HIL_ACTUATOR_CONTROLS at sim %.3f s: lockstep%s",
                     self.sim_time_s, "" if self.speed_factor is None
                     else f" at {self.speed_factor:g}x real time")
            if self.on_lock is not None:
                self.on_lock(self)
        if self.speed_factor is None:
            self._send_at = now
        else:
            self._send_at = self._pace_wall0 + ((self.plant.tick - self._pace_tick0) * self.dt_s
                                                / self.speed_factor)
        return 1

    # ------------------------------------------------------------------ reporting
    def _status(self, now: float) -> None:
        lc = self.transport.counters
        c = self.counters
        cur = (now, self.plant.tick, c.sensor_out, c.actuator_in)
        prev = self._status_prev or (self.wall_start, 0, 0, 0)
        self._status_next = now + self.status_interval_s
        self._status_prev = cur
        dt = max(1e-9, cur[0] - prev[0])
        ticks = cur[1] - prev[1] if cur[1] >= prev[1] else cur[1]
        log.info("sitl epoch %d: sim %.1f s, %.1fx real time, HIL_SENSOR %.0f/s out, "
                 "actuators %.0f/s in, dropped %d, timeouts %d, bad frames %d",
                 c.epochs, self.sim_time_s, ticks * self.dt_s / dt, (cur[2] - prev[2]) / dt,
                 (cur[3] - prev[3]) / dt, lc.dropped, c.timeouts,
                 lc.bad_crc + lc.unknown_ids)

    def summary(self) -> dict[str, Any]:
        """Counters of the bridge, the link and the forwarder, plus the hashes."""
        wall = time.monotonic() - self.wall_start
        return {
            "epochs": self.counters.epochs,
            "sim_time_s": self.sim_time_s,
            "wall_time_s": wall,
            "bridge": self.counters.as_dict(),
            "link": self.transport.counters.as_dict(),
            "forward": self.forwarder.counters.as_dict(),
            "outputs": {"clamped": self.channel_map.counters.clamped,
                        "nonfinite": self.channel_map.counters.nonfinite},
            "bad_fields": self.guard.as_dict(),
            "actuator_sha256": self.actuator_hash.hexdigest(),
            "state_sha256": hashlib.sha256(self.plant.x.tobytes()).hexdigest(),
        }

    def summary_line(self) -> str:
        s = self.summary()
        b, lk = s["bridge"], s["link"]
        return (f"sitl: {s['epochs']} epoch(s), sim {s['sim_time_s']:.2f} s in "
                f"{s['wall_time_s']:.1f} s wall, {b['steps']} steps, {b['actuator_in']} "
                f"actuator msgs, timeouts {b['timeouts']}, dropped {lk['dropped']}, bad frames "
                f"{lk['bad_crc'] + lk['unknown_ids']}, clamped {s['outputs']['clamped']}, "
                f"non-finite {s['outputs']['nonfinite']}, bad fields {s['bad_fields']['bad']}")

    def run(self, duration_s: float | None = None, *, stop: Callable[[], bool] | None = None,
            poll_s: float = 0.05) -> dict[str, Any]:
        """Serve until the current epoch's sim time reaches ``duration_s`` (None: forever) or
        ``stop()`` is true (checked at least every ``poll_s``). Returns :meth:`summary`."""
        end_us = None if duration_s is None else round(duration_s * 1e6)
        while not (stop is not None and stop()):
            self.service(poll_s)
            if end_us is not None and self._phase != _IDLE and self.plant.time_us >= end_us:
                break
        return self.summary()

    def close(self) -> None:
        """Close the link (and the tlog, flushed) and the ground-station sockets. Idempotent."""
        self.ep.close()
        self.forwarder.close()
