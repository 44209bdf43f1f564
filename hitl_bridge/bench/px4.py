"""Lockstep speed against the real PX4 SITL (``hitl-bridge bench --only px4``; issue 9 item 6).

Two phases on the same PX4 build, each with a fresh PX4 on the ground, disarmed, as fast as
it answers (PX4 cannot be handed from one simulator to another: it does not reconnect):

1. **bare**: a peer with no physics. Every HIL_SENSOR (noise-only accelerometer, gyro,
   magnetometer, barometer, airspeed, temperature) and a HIL_GPS every 25th tick are packed
   before PX4 starts; per step the peer writes the next prepared bytes and waits for one
   HIL_ACTUATOR_CONTROLS, which it finds by scanning MAVLink 2 headers (no CRC, no decoding:
   TCP does not corrupt). This is what PX4 alone allows.
2. **bridge**: :class:`~hitl_bridge.bridge.lockstep.SimBridge` with the plant, ``--speed max``.

Each phase waits for PX4's first actuator message, lets ``settle_s`` of wall time pass (PX4's
start-up work), then counts lockstep steps over ``window_s``. The two phases run twice, in
turn (``run(repeats=2)``), and the faster run of each counts (``*_min``: the slower). Figures:
``px4_lockstep_steps_per_s`` (bridge), ``px4_lockstep_bare_steps_per_s``,
``px4_lockstep_ratio_to_bare`` (goal >= 0.9) and ``px4_lockstep_bridge_cpu_us_per_step`` (this
process's CPU time per step in the bridge window: the bridge's share of a step; the rest of
the step, 1e6 / steps_per_s minus that, is PX4 and the kernel). Without a PX4 build (found as
the PX4 tests find it: ``HITL_BRIDGE_PX4``, else ``../shared/px4-sitl/run-px4-sitl``) it
returns no figures and says so on stderr.

Where the time goes (issue 9 item 6; the 2-core development machine shared with four other
engineers' work, load average 8-21, PX4 main 752ecd3 disarmed). Per locked step, medians from
timers around the bridge's calls at load 8 (808 steps/s in that run): the plant step 52 us;
sampling the sensors, packing HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION (PX4 asks for the
last at 200 Hz) and framing 112 us; ``send`` 326 us, most of it PX4's own step: the send
wakes PX4, which preempts the bridge on the shared cores and has usually answered by the time
the send returns (the wait for its answer afterwards: 36 us median; that run was under
``nice -n 2``; one after the socket change, not niced, at load 24: plant 78 us, send 222 us of
which the socket write 53 us, wait 499 us, 417 steps/s: there PX4's step shows in the wait).
The bare peer's whole step
is PX4's step, 330-460 us (2,170-3,000 steps/s). So what the bridge adds per step is its own
Python work, about 200 us at that load (about 60 us on a quiet machine, estimated from
README's plant step 15 us and loopback step 73-80 us with a 22 us autopilot), and the ratio's
ceiling is PX4's step over PX4's step plus that: about 0.6 here, 0.85 quiet
(``scripts/profile_px4_step.py`` measures this breakdown). The 0.9 goal needs the bridge's step
below about 11 % of PX4's (about 37 us), less than the plant and its sensors cost in
Python. The rest of the spread (means two to three times the medians, runs from 0.14 to 0.45
at load 16-22) is in the socket write and the wait (means 793 and 295 us against medians 438
and 36 us), not in the bridge's code: waiting for a core at the two hand-overs of a step.
Cut here: the simulator socket was in timeout mode, so Python ran a ``poll()`` before every
``recv`` and ``sendall`` (strace: three wait syscalls per round trip, now one). Its
effect is not measurable here: ``hitl-bridge bench --only px4`` before it 0.42 (load 7) and
0.45 (load 20), after it 0.14 (load 17) and 0.17 (load 22), single runs in which the bare
peer alone moved from 750 to 1,760 steps/s.
"""

from __future__ import annotations

import logging
import math
import os
import select
import shutil
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.px4_launch import Px4Process, find_px4, free_px4_instance, param_env
from hitl_bridge.bridge.px4_params import read_param_file
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.paths import CONFIG_DIR

log = logging.getLogger(__name__)

REPO_ROOT = CONFIG_DIR.parent
DEFAULT_PX4 = REPO_ROOT.parent / "shared" / "px4-sitl" / "run-px4-sitl"
PARAMS = CONFIG_DIR / "px4" / "dual_system_hybrid.params"
DT_US = 4000
_ID_ACT = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def find_default_px4() -> Path | None:
    """HITL_BRIDGE_PX4, else ../shared/px4-sitl/run-px4-sitl beside the repository."""
    env = os.environ.get("HITL_BRIDGE_PX4")
    if env:
        return Path(env)
    return DEFAULT_PX4 if DEFAULT_PX4.exists() else None


def _free_instance() -> int:
    k = free_px4_instance()
    if k is None:
        raise RuntimeError("no free PX4 instance (ports 4560+k)")
    return k


def prepared_frames(n_ticks: int, seed: int = 0) -> list[bytes]:
    """Per tick the bytes to send: HIL_GPS every 25th tick, then HIL_SENSOR (id 0), with white
    noise on every value (PX4 marks a repeating sensor stale)."""
    rng = np.random.default_rng(seed)
    mav = mavlink2.MAVLink(None, 1, 51)
    g = G0_M_S2
    acc = rng.normal(0.0, 0.02, (n_ticks, 3)) + [0.0, 0.0, -g]
    gyro = rng.normal(0.0, 0.002, (n_ticks, 3))
    mag = rng.normal(0.0, 0.002, (n_ticks, 3)) + [0.21, 0.0, 0.42]
    baro = rng.normal(0.0, 0.01, (n_ticks, 3))
    fields = (1 << 13) - 1
    out: list[bytes] = []
    for k in range(n_ticks):
        t = k * DT_US
        parts = []
        if k % 25 == 0:
            parts.append(mavlink2.MAVLink_hil_gps_message(
                t, 3, 473977420 + int(rng.integers(-5, 6)), 85455940 + int(rng.integers(-5, 6)),
                488000 + int(rng.integers(-50, 51)), 30, 40, 0, 0, 0, 0, 65535, 10).pack(mav))
        parts.append(mavlink2.MAVLink_hil_sensor_message(
            t, *acc[k], *gyro[k], *mag[k], 1013.25 + baro[k, 0], baro[k, 1] * 0.01,
            baro[k, 2], 20.0 + baro[k, 0], fields, 0).pack(mav))
        out.append(b"".join(parts))
    return out


def _count_actuators(buf: bytearray) -> int:
    """Remove the whole MAVLink 2 frames at the front of ``buf``; the number of
    HIL_ACTUATOR_CONTROLS among them."""
    n = 0
    i = 0
    size = len(buf)
    while i < size:
        if buf[i] != 0xFD:
            i += 1
            continue
        if size - i < 12:
            break
        end = i + 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
        if end > size:
            break
        if buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16) == _ID_ACT:
            n += 1
        i = end
    del buf[:i]
    return n


def _px4(build_path: Path, k: int, work: Path, name: str) -> Px4Process:
    env = param_env(read_param_file(PARAMS))
    env["PX4_SIM_SPEED_FACTOR"] = "10"
    env["PX4_PARAM_SDLOG_MODE"] = "-1"  # no ULog: its writes are PX4's, not the link's cost
    return Px4Process(find_px4(build_path), k, env=env, log_path=work / f"{name}.log",
                      workdir=work / name)


def bare_phase(build_path: Path, k: int, work: Path, settle_s: float, window_s: float,
               boot_timeout_s: float = 120.0) -> float:
    """Lockstep steps per second of the bare peer against a fresh PX4 (module doc)."""
    n_ticks = 250 * int(30 + 40 * (settle_s + window_s))  # enough for 40x real time
    frames = prepared_frames(n_ticks)
    srv = socket.socket()
    srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    srv.bind(("127.0.0.1", 4560 + k))
    srv.listen(1)
    px4 = _px4(build_path, k, work, "bare")
    px4.start()
    conn: socket.socket | None = None
    try:
        srv.settimeout(boot_timeout_s)
        conn, _ = srv.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        buf = bytearray()
        tick = 0
        wall0 = time.monotonic()
        locked_at: float | None = None
        t_start = t_end = 0.0
        s_start = s_end = 0
        deadline = wall0 + boot_timeout_s
        while tick < n_ticks:
            conn.sendall(frames[tick])
            tick += 1
            got = 0
            while not got:
                now = time.monotonic()
                if locked_at is None:
                    # before PX4 answers: real-time pacing (PROTOCOL.md), one tick per 4 ms
                    wait = wall0 + tick * DT_US * 1e-6 - now
                    if wait <= 0:
                        break
                    if now > deadline:
                        raise RuntimeError("PX4 did not answer in lockstep")
                else:
                    wait = 5.0
                r, _, _ = select.select([conn], [], [], wait)
                if r:
                    data = conn.recv(65536)
                    if not data:
                        raise RuntimeError("PX4 closed the link")
                    buf += data
                    got = _count_actuators(buf)
                elif locked_at is not None:
                    raise RuntimeError("PX4 stopped answering")
            if got and locked_at is None:
                locked_at = time.monotonic()
            if locked_at is not None:
                now = time.monotonic()
                if not s_start and now >= locked_at + settle_s:
                    t_start, s_start = now, tick
                if s_start and now >= t_start + window_s:
                    t_end, s_end = now, tick
                    break
        if not s_end:
            raise RuntimeError("the prepared frames ran out before the window ended")
        # stop PX4 while its clock still runs (its shutdown needs it)
        px4.request_stop()
        try:
            while px4.poll() is None and tick < n_ticks:
                conn.sendall(frames[tick])
                tick += 1
                r, _, _ = select.select([conn], [], [], 0.05)
                if r and not conn.recv(65536):
                    break
        except OSError:  # PX4 closed the link on its way out
            pass
        return (s_end - s_start) / (t_end - t_start)
    finally:
        px4.stop_now(2.0)
        if conn is not None:
            conn.close()
        srv.close()


def bridge_phase(build_path: Path, k: int, work: Path, settle_s: float, window_s: float,
                 boot_timeout_s: float = 120.0) -> tuple[float, float]:
    """(steps per second, this process's CPU us per step) of the bridge against a fresh PX4."""
    from hitl_bridge.bridge.lockstep import SimBridge
    from hitl_bridge.bridge.sitl_run import warm_up_plant
    from hitl_bridge.experiments.loopback import build_plant

    plant = build_plant()
    warm_up_plant(plant)
    bridge = SimBridge(plant, f"tcpin://127.0.0.1:{4560 + k}", speed_factor=None,
                       status_interval_s=1e9)
    px4 = _px4(build_path, k, work, "bridge")
    px4.start()
    try:
        deadline = time.monotonic() + boot_timeout_s
        while not bridge.locked:
            bridge.service(0.05)
            if time.monotonic() > deadline or px4.poll() is not None:
                raise RuntimeError(f"PX4 did not lock: {px4.last_line(2)}")
        t_lock = time.monotonic()
        while time.monotonic() < t_lock + settle_s:
            bridge.service(0.05)
        t0, c0, s0 = time.monotonic(), time.process_time(), bridge.counters.steps
        while time.monotonic() < t0 + window_s:
            bridge.service(0.05)
        t1, c1, s1 = time.monotonic(), time.process_time(), bridge.counters.steps
        px4.request_stop()
        while px4.poll() is None:
            bridge.service(0.05)
        steps = s1 - s0
        return steps / (t1 - t0), (c1 - c0) * 1e6 / max(1, steps)
    finally:
        px4.stop_now(2.0)
        bridge.close()


def run(settle_s: float = 3.0, window_s: float = 10.0,
        repeats: int = 2) -> dict[str, float | int]:
    """The module doc's figures; each phase runs ``repeats`` times (bare, bridge, bare, ...)
    and the fastest run of each counts, as the loopback bench takes its best of five: the bare
    peer alone runs in one of two modes here, about 4,900 or about 6,900 steps/s from one
    fresh PX4 to the next, so one run of each gave ratios from 0.53 to 0.96 for the same
    code. ``*_min`` are the slowest runs, to show that spread."""
    path = find_default_px4()
    if path is None:
        print("[px4] no PX4 SITL build (HITL_BRIDGE_PX4, ../shared/px4-sitl): skipped",
              file=sys.stderr)
        return {}
    k = _free_instance()
    work = Path(tempfile.mkdtemp(prefix="hitl-bridge-bench-px4-"))
    bares: list[float] = []
    bridged: list[tuple[float, float]] = []
    try:
        for _ in range(max(1, repeats)):
            bares.append(bare_phase(path, k, work, settle_s, window_s))
            bridged.append(bridge_phase(path, k, work, settle_s, window_s))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    bare = max(bares)
    best, cpu_us = max(bridged)
    return {
        "px4_lockstep_steps_per_s": best,
        "px4_lockstep_bare_steps_per_s": bare,
        "px4_lockstep_ratio_to_bare": best / bare if bare > 0 else math.nan,
        "px4_lockstep_bridge_cpu_us_per_step": cpu_us,
        "px4_lockstep_steps_per_s_min": min(b for b, _ in bridged),
        "px4_lockstep_bare_steps_per_s_min": min(bares),
        "px4_lockstep_repeats": len(bares),
    }
