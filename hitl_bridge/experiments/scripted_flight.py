"""A scripted flight's helpers: `hitl-bridge` as a child process and a pymavlink ground station.

Used by :mod:`hitl_bridge.experiments.px4_mission` and the PX4 SITL tests
(``tests/bridge/test_px4_sitl.py``, ``tests/bridge/test_px4_faults.py``); the ground station
works against PX4 and against the stand-in's ground-station server alike
(``tests/experiments/test_scripted_flight.py``). Every wait has a timeout and raises the
caller's ``error`` class (a test's AssertionError, the experiment's own error) naming what it
waited for.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hitl_bridge.core.paths import REPO_ROOT
from hitl_bridge.mavlink.mavfile import TransportMavfile

#: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT (mission items)
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
#: MAV_CMD_SET_MESSAGE_INTERVAL
CMD_SET_MESSAGE_INTERVAL = 511

#: A mission item for :meth:`GroundStationClient.upload`: (MAV_CMD, (param1..4), lat degE7,
#: lon degE7, altitude above home m).
MissionTuple = tuple[int, tuple[float, float, float, float], int, int, float]


class BridgeProcess:
    """``python -m hitl_bridge ARGS`` as a child process; its stdout lines kept by a thread,
    its stderr written to ``stderr_path``. ``env``: the child's whole environment (None: this
    process's)."""

    def __init__(self, args: list[str], stderr_path: Path, env: dict[str, str] | None = None,
                 *, error: type[Exception] = RuntimeError) -> None:
        self.stderr_path = stderr_path
        self.error = error
        self.lines: list[str] = []
        self.killed = False  #: stop() had to SIGKILL it
        self._cv = threading.Condition()
        with stderr_path.open("w") as err:
            self.proc = subprocess.Popen([sys.executable, "-m", "hitl_bridge", *args],
                                         cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=err,
                                         text=True, env=dict(os.environ) if env is None else env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for ln in self.proc.stdout:
            with self._cv:
                self.lines.append(ln.rstrip("\n"))
                self._cv.notify_all()
        with self._cv:
            self._cv.notify_all()

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def last_error(self) -> str:
        """The child's last ``error:`` line (else its last stderr line)."""
        err = self.stderr().splitlines()
        errs = [ln for ln in err if ln.startswith("error:")]
        return (errs or err or ["(nothing on stderr)"])[-1]

    def failure_detail(self) -> str:
        """What a failed wait reports of the child (a subclass may show more)."""
        return self.last_error()

    def wait_line(self, pred: Callable[[str], bool], what: str, timeout_s: float) -> str:
        """The first stdout line ``pred`` accepts; raises ``error`` after ``timeout_s`` or if
        the child exits first."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while True:
                for ln in self.lines:
                    if pred(ln):
                        return ln
                if self.proc.poll() is not None and not self._reader.is_alive():
                    raise self.error(f"hitl-bridge exited ({self.proc.returncode}) before "
                                     f"{what}: {self.failure_detail()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self.error(f"timed out waiting for {what}: {self.failure_detail()}")
                self._cv.wait(min(left, 0.5))

    def stop(self, timeout_s: float = 120.0) -> int:
        """SIGTERM, then SIGKILL after ``timeout_s`` (:attr:`killed`); the exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.killed = True
            self.proc.kill()
            rc = self.proc.wait(timeout=10)
        self._reader.join(timeout=10)
        return rc


class GroundStationClient:
    """A pymavlink ground station (sysid 255, compid 190) listening on UDP ``port`` (where
    PX4 sends its API link, 14540 + instance) for vehicle ``sysid``; ``port`` 0 binds the
    port the kernel picks, which ``self.port`` then holds. ``link``: a transport URL to talk
    on instead (e.g. ``memory://NAME``, the stand-in's server holding the other end; ``port``
    is then ignored and ``self.port`` is 0).

    It keeps what scripted flights wait on (times: the vehicle's ``time_boot_ms``): the last
    HEARTBEAT of component 1 and its armed flag, the relative altitude and position from
    GLOBAL_POSITION_INT, the VTOL and landed states, STATUSTEXTs, and records of
    ATTITUDE_TARGET, ATTITUDE and EXTENDED_SYS_STATE. Waits default to
    ``stage_timeout_s``."""

    def __init__(self, port: int, sysid: int, *, error: type[Exception] = RuntimeError,
                 stage_timeout_s: float = 120.0, link: str | None = None) -> None:
        from pymavlink import mavutil

        if link is not None:
            self.m: Any = TransportMavfile(link, source_system=255, source_component=190)
            self.port = 0
        else:
            self.m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", source_system=255,
                                                source_component=190, dialect="common")
            self.port = int(self.m.port.getsockname()[1])  #: the bound port (``port`` unless 0)
        self.sysid = sysid
        self.error = error
        self.stage_timeout_s = stage_timeout_s
        self.t_ms = 0  #: the latest time_boot_ms seen
        self.hb: Any = None  #: the last HEARTBEAT of the autopilot (component 1)
        self.armed: bool | None = None
        self.alt_m = float("nan")  #: altitude above home (GLOBAL_POSITION_INT.relative_alt)
        self.lat_lon: tuple[float, float] | None = None
        #: horizontal speed over the ground, m/s (GLOBAL_POSITION_INT.vx, vy)
        self.ground_speed_m_s = float("nan")
        self.vtol: int | None = None  #: MAV_VTOL_STATE
        self.landed: int | None = None  #: MAV_LANDED_STATE
        self.targets: list[tuple[float, float, float, float, float]] = []  # t_s, q_wxyz
        self.attitude: list[tuple[float, float, float, float]] = []  # t_s, rpy rad
        self.vtol_log: list[tuple[float, int, int]] = []  # t_s, vtol_state, landed_state
        self.texts: list[str] = []
        self._replies: list[Any] = []

    def close(self) -> None:
        self.m.close()

    def state(self) -> str:
        """The state a failed wait reports."""
        return (f"t_ms={self.t_ms} alt_m={self.alt_m:.1f} vtol={self.vtol} "
                f"landed={self.landed} armed={self.armed}")

    def pump(self, timeout_s: float = 0.2) -> None:
        """Take what arrives for ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.m.recv_match(blocking=True,
                                    timeout=max(0.005, deadline - time.monotonic()))
            if msg is not None and msg.get_srcSystem() == self.sysid:
                self._take(msg)
            if time.monotonic() >= deadline:
                return

    def _take(self, msg: Any) -> None:
        t = msg.get_type()
        if t == "ATTITUDE_TARGET":
            self.t_ms = max(self.t_ms, msg.time_boot_ms)
            self.targets.append((msg.time_boot_ms * 1e-3, *msg.q))
        elif t == "ATTITUDE":
            self.t_ms = max(self.t_ms, msg.time_boot_ms)
            self.attitude.append((msg.time_boot_ms * 1e-3, msg.roll, msg.pitch, msg.yaw))
        elif t == "EXTENDED_SYS_STATE":
            self.vtol, self.landed = msg.vtol_state, msg.landed_state
            self.vtol_log.append((self.t_ms * 1e-3, msg.vtol_state, msg.landed_state))
        elif t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.hb = msg
            self.armed = bool(msg.base_mode & 128)
        elif t == "GLOBAL_POSITION_INT":
            self.t_ms = max(self.t_ms, msg.time_boot_ms)
            self.alt_m = msg.relative_alt * 1e-3
            self.lat_lon = (msg.lat * 1e-7, msg.lon * 1e-7)
            self.ground_speed_m_s = math.hypot(msg.vx, msg.vy) * 0.01
        elif t == "STATUSTEXT":
            self.texts.append(msg.text)
        elif t in ("COMMAND_ACK", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            self._replies.append(msg)

    def wait(self, what: str, cond: Callable[[], bool], timeout_s: float | None = None) -> None:
        """Pump until ``cond()``; raises ``error`` after ``timeout_s`` (default
        ``stage_timeout_s``)."""
        deadline = time.monotonic() + (self.stage_timeout_s if timeout_s is None else timeout_s)
        while not cond():
            if time.monotonic() > deadline:
                raise self.error(f"timed out waiting for {what}; {self.state()}; the vehicle "
                                 f"said {self.texts[-8:]}")
            self.pump(0.1)

    def _reply(self, pred: Callable[[Any], bool], timeout_s: float) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for r in self._replies:
                if pred(r):
                    self._replies.remove(r)
                    return r
            self.pump(0.05)
        return None

    def command(self, cmd: int, *params: float, timeout_s: float = 1.0) -> int:
        """COMMAND_LONG; the COMMAND_ACK's result (three tries of ``timeout_s``), -1 without
        one."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for attempt in range(3):
            self._replies.clear()
            self.m.mav.command_long_send(self.sysid, 1, cmd, attempt, *p)
            ack = self._reply(lambda r: r.get_type() == "COMMAND_ACK" and r.command == cmd,
                              timeout_s)
            if ack is not None:
                return int(ack.result)
        return -1

    def until_accepted(self, what: str, cmd: int, *params: float,
                       timeout_s: float | None = None) -> None:
        """Repeat a command the vehicle refuses for now (arming before the estimator is
        ready, a transition during take-off) until it is accepted."""
        deadline = time.monotonic() + (self.stage_timeout_s if timeout_s is None else timeout_s)
        while (res := self.command(cmd, *params)) != 0:
            if time.monotonic() > deadline:
                raise self.error(f"{what}: the vehicle kept answering {res}; it said "
                                 f"{self.texts[-8:]}")
            self.pump(0.5)

    def stream(self, msg_id: int, interval_us: int) -> int:
        """SET_MESSAGE_INTERVAL; the COMMAND_ACK's result."""
        return self.command(CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)

    def upload(self, items: list[MissionTuple]) -> None:
        """The MAVLink mission protocol: MISSION_COUNT, one MISSION_ITEM_INT per request,
        MISSION_ACK accepted (three tries of the whole exchange)."""
        for _ in range(3):
            self._replies.clear()
            self.m.mav.mission_count_send(self.sysid, 1, len(items), 0)
            while True:
                r = self._reply(lambda r: r.get_type() in (
                    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), 3.0)
                if r is None:
                    break  # lost: start again
                if r.get_type() == "MISSION_ACK":
                    if r.type == 0:
                        return
                    raise self.error(f"the vehicle refused the mission (MISSION_ACK type "
                                     f"{r.type}); it said {self.texts[-4:]}")
                cmd, (p1, p2, p3, p4), lat, lon, alt = items[r.seq]
                self.m.mav.mission_item_int_send(
                    self.sysid, 1, r.seq, FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, int(r.seq == 0), 1,
                    p1, p2, p3, p4, lat, lon, alt, 0)
        raise self.error("the mission upload got no answer from the vehicle")
