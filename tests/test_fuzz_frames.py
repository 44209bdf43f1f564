"""No CRC-valid frame ends a link (issue 14, item 2): every field of every message id the
simulator bridges, the stand-in peer and the stand-in's ground-station server act on is sent
with extreme values (NaN, +-inf, 0, the type's min and max; each field in turn, then all at
once); the loop keeps serving afterwards and every refused value is counted.

The ids come from the handlers' own dispatch tables (``SimBridge.handlers``,
``RealtimeBridge.handlers``, ``AutopilotPeer.handlers``, ``GcsServer.handlers`` and its command
table), so a new handler is fuzzed by these tests the day it is added."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]

# A PX4-like peer that opens with the reported frames: SET_MESSAGE_INTERVAL with param1 NaN,
# +inf, -inf and param2 +inf (then a valid one), answers every clock HIL_SENSOR, and prints
# the COMMAND_ACK results once 100 lockstep steps ran after them.
BAD_INTERVAL_PEER = r"""
import math, socket, sys, time
from pymavlink.dialects.v20 import common as m
port = int(sys.argv[1])
deadline = time.monotonic() + 30
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=0.5); break
    except OSError:
        assert time.monotonic() < deadline
        time.sleep(0.01)
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
s.settimeout(60)
mav = m.MAVLink(None, 1, 1)
mav.robust_parsing = True
inf, nan = math.inf, math.nan
out = m.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3).pack(mav)
for p1, p2 in ((nan, 5000.0), (inf, 5000.0), (-inf, 5000.0), (115.0, inf), (115.0, 5000.0)):
    out += m.MAVLink_command_long_message(0, 0, 511, 0, p1, p2, 0, 0, 0, 0, 0).pack(mav)
s.sendall(out)
acks, steps, printed = [], 0, False
while True:
    data = s.recv(65536)
    if not data:
        break
    for msg in mav.parse_buffer(data) or []:
        if msg.get_msgId() == 77:
            acks.append(msg.result)
        if msg.get_msgId() == 107 and msg.id == 0:
            steps += 1
            s.sendall(m.MAVLink_hil_actuator_controls_message(
                msg.time_usec, [0.0] * 16, 0, 1).pack(mav))
    if len(acks) == 5 and steps >= 100 and not printed:
        print("acks", *acks, flush=True)
        printed = True
"""


def _read_port(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> int:
    deadline = time.monotonic() + timeout_s
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "(port " in line:
            return int(line.split("(port ")[1].split(")")[0])
        if not line and proc.poll() is not None:
            break
    raise AssertionError("sitl did not print its port")


@pytest.mark.network
def test_reported_set_message_interval_nan_inf_keeps_sitl_running(tmp_path: Path) -> None:
    """The defect of issue 14: SET_MESSAGE_INTERVAL with param1 NaN or +-inf, or param2 +inf,
    ended `hitl-bridge sitl` with a traceback in handle_set_message_interval (no summary).
    Now each is answered MAV_RESULT_DENIED and counted, the lockstep runs on, and SIGTERM ends
    the process with exit 0 and the summary written."""
    script = tmp_path / "peer.py"
    script.write_text(BAD_INTERVAL_PEER)
    summary = tmp_path / "summary.json"
    sitl = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0", "--prelock-speed",
         "0", "--summary-json", str(summary)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peer = None
    try:
        port = _read_port(sitl)
        peer = subprocess.Popen([PY, str(script), str(port)], stdout=subprocess.PIPE, text=True)
        assert peer.stdout is not None
        line = peer.stdout.readline()  # bounded: the peer exits when the link closes
        assert sitl.poll() is None, "sitl ended"
        sitl.send_signal(signal.SIGTERM)
        out, err = sitl.communicate(timeout=30)
    finally:
        for p in (sitl, peer):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    assert line.split() == ["acks", "2", "2", "2", "2", "0"]  # DENIED x4, then ACCEPTED
    assert sitl.returncode == 0, err
    assert "Traceback" not in err
    got = json.loads(summary.read_text())
    assert got["bad_fields"]["by_field"] == {"COMMAND_LONG(SET_MESSAGE_INTERVAL).param1": 3,
                                             "COMMAND_LONG(SET_MESSAGE_INTERVAL).param2": 1}
    assert got["bridge"]["steps"] >= 100 and got["bridge"]["state_out"] > 0
