"""The SITL bridge against separate processes over real TCP on loopback: bit-for-bit equality
with the in-process loopback, and an autopilot killed and restarted ten times (``network``:
the process boundary over a socket is the point); the commands' bad arguments, refused before
any link opens."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import plant_fixtures
import pytest
from net_helpers import read_port, reap

from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.experiments.loopback import (
    build_autopilot,
    build_plant,
    run_loopback,
    run_two_processes,
)

PY = sys.executable
ROOT = Path(__file__).resolve().parents[2]


def _fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.network
@pytest.mark.parametrize("estimator", ["ideal", "sensors"])
def test_two_processes_over_tcp_equal_the_in_process_loopback(tmp_path: Path,
                                                              estimator: str) -> None:
    """`hitl-bridge sitl` + `hitl-bridge autopilot` over TCP fly the RW hover with the same
    actuator stream and final plant state, bit for bit, as run_loopback with the same seed,
    with the truth-fed estimator (HIL_STATE_QUATERNION every tick) and with the sensor
    estimator (HIL_SENSOR + HIL_GPS). The bridge holds tick 0 until the autopilot answers it
    (``--prelock-speed 0``): the lock tick is 0 by protocol, however long the autopilot process
    takes to start (the assertion below failed on a slow machine with the old 0.05x pacing)."""
    seed, duration = 3, 2.0
    got = run_two_processes(seed, duration, workdir=tmp_path,
                            autopilot_args=["--hover", "5", "--estimator", estimator],
                            sitl_args=["--tlog", str(tmp_path / "sitl.tlog")])
    plant = build_plant(seed=seed)
    r = run_loopback(plant, build_autopilot(hover_alt_m=5.0, estimator=estimator), duration)
    assert got["bridge"]["steps"] == r.steps == 500
    assert got["bridge"]["prelock_steps"] == 0
    assert got["actuator_sha256"] == r.summary["actuator_sha256"]
    assert got["state_sha256"] == r.summary["state_sha256"]
    assert (tmp_path / "sitl.tlog").stat().st_size > 500 * 77  # every frame, both ways


# A minimal PX4-like peer (pymavlink only: starts in a fraction of a second): HEARTBEAT on
# connect, then one lockstep HIL_ACTUATOR_CONTROLS per clock HIL_SENSOR.
PEER = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as m
port = int(sys.argv[1])
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=0.5); break
    except OSError:
        time.sleep(0.0005)
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
mav = m.MAVLink(None, 1, 1)
s.sendall(m.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3).pack(mav))
mav.robust_parsing = True
while True:
    data = s.recv(65536)
    if not data:
        break
    for msg in mav.parse_buffer(data) or []:
        if msg.get_msgId() == 107 and msg.id == 0:
            s.sendall(m.MAVLink_hil_actuator_controls_message(
                msg.time_usec, [0.0] * 16, 0, 1).pack(mav))
"""


@pytest.mark.network
def test_autopilot_killed_and_restarted_ten_times(tmp_path: Path) -> None:
    """Each new connection is a new epoch (time from 0, counted); the bridge never hangs
    (every wait below is bounded) and leaks no descriptor or thread."""
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    plant = plant_fixtures.plant()
    fds0, threads0 = _fds(), threading.active_count()
    bridge = SimBridge(plant, "tcpin://127.0.0.1:0", timeout_s=0.2, status_interval_s=1e9)
    port = bridge.transport.port  # type: ignore[attr-defined]
    stop = threading.Event()
    worker = threading.Thread(target=bridge.run, kwargs={"stop": stop.is_set, "poll_s": 0.02})
    worker.start()
    steps_per_epoch: list[int] = []
    try:
        for i in range(10):
            proc = subprocess.Popen([PY, str(script), str(port)])
            try:
                deadline = time.monotonic() + 20.0
                while not (bridge.counters.epochs == i + 1 and plant.tick >= 25):
                    assert time.monotonic() < deadline, f"epoch {i + 1} never ran"
                    time.sleep(0.01)
                steps_per_epoch.append(plant.tick)
            finally:
                proc.send_signal(signal.SIGKILL)
                proc.wait(timeout=10)
            deadline = time.monotonic() + 10.0
            while bridge.counters.disconnects < i + 1:
                assert time.monotonic() < deadline, "the bridge did not notice the kill"
                time.sleep(0.01)
            assert _fds() <= fds0 + 2  # listener + the old client at most: nothing piles up
    finally:
        stop.set()
        worker.join(timeout=10)
        bridge.close()
    assert not worker.is_alive()
    assert bridge.counters.epochs == 10 and bridge.transport.counters.reconnects == 9
    assert bridge.counters.disconnects == 10
    assert bridge.counters.prelock_steps >= 0 and min(steps_per_epoch) >= 25
    assert _fds() == fds0 and threading.active_count() == threads0


@pytest.mark.parametrize("argv", [
    ["sitl", "--listen", "foo://x"],
    ["sitl", "--speed", "-1"],
    ["sitl", "--speed", "fast"],
    ["sitl", "--instances", "2"],
    ["sitl", "--px4", "/nonexistent/px4"],
    ["sitl", "--listen", "tcpin://127.0.0.1:0", "--px4-params", "/nonexistent.params"],
    ["hitl", "--device", "/dev/nonexistent_tty", "--duration", "1"],
    ["autopilot", "--connect", "bogus"],
    ["autopilot", "--controller", "no_such_controller"],
])
def test_bad_arguments_are_one_line_and_exit_2(argv: list[str]) -> None:
    p = subprocess.run([PY, "-m", "hitl_bridge", *argv], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in p.stderr


@pytest.mark.network
def test_sigterm_ends_sitl_cleanly_with_the_tlog_flushed(tmp_path: Path) -> None:
    """SIGTERM while an autopilot is connected: exit 0, one summary line, and a tlog that
    pymavlink reads back to the last complete record. Tick 0 is held until the peer answers
    (``--prelock-speed 0``): with PX4's real-time pre-lock pacing a peer slower than one tick to
    answer its first frame gets zero-input ticks it never answers, and the count below would
    depend on the machine's speed."""
    from pymavlink import mavutil

    tlog = tmp_path / "run.tlog"
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    sitl = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0", "--tlog",
         str(tlog), "--prelock-speed", "0", "--speed", "max"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    peer = None
    try:
        port = read_port(sitl)
        peer = subprocess.Popen([PY, str(script), str(port)])
        deadline = time.monotonic() + 20
        while (not tlog.exists() or tlog.stat().st_size < 20000) and time.monotonic() < deadline:
            time.sleep(0.05)
        sitl.send_signal(signal.SIGTERM)
        out, _ = sitl.communicate(timeout=20)
    finally:
        reap(sitl, peer)
    assert sitl.returncode == 0
    assert sum(ln.startswith("sitl: 1 epoch(s)") for ln in out.splitlines()) == 1
    log = mavutil.mavlink_connection(str(tlog))
    n = {"HIL_SENSOR": 0, "HIL_ACTUATOR_CONTROLS": 0}
    while (m := log.recv_match()) is not None:
        if m.get_type() in n:
            n[m.get_type()] += 1
    log.close()
    assert n["HIL_SENSOR"] > 100
    assert n["HIL_SENSOR"] - n["HIL_ACTUATOR_CONTROLS"] in (0, 1)  # lockstep, last in flight


@pytest.mark.network
def test_px4_params_are_applied_after_the_first_actuator_message(tmp_path: Path) -> None:
    """--px4-params: PARAM_SET goes out on its own socket once the autopilot answered, while
    the lockstep keeps running (the fake PX4 API port never echoes: the loop must not wait)."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink2

    from hitl_bridge.mavlink.mav import Framer

    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", 0))
    api.settimeout(15.0)
    script = tmp_path / "peer.py"
    script.write_text(PEER)
    summary = tmp_path / "s.json"
    sitl = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0", "--duration", "4",
         "--speed", "max",
         "--px4-params", str(ROOT / "configs/px4/dual_system_hybrid.params"),
         "--px4-params-url", f"udpout://127.0.0.1:{api.getsockname()[1]}",
         "--summary-json", str(summary)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    peer = None
    try:
        port = read_port(sitl)
        peer = subprocess.Popen([PY, str(script), str(port)])
        data, _ = api.recvfrom(65536)
        assert sitl.wait(timeout=60) == 0
    finally:
        api.close()
        reap(sitl, peer)
    assert [f.msg_id for f in Framer().feed(data)] == [mavlink2.MAVLINK_MSG_ID_PARAM_SET]
    got = json.loads(summary.read_text())
    assert got["bridge"]["steps"] == 1000 and got["bridge"]["timeouts"] == 0
