"""Kill and restart the autopilot N times against one ``hitl-bridge sitl`` process (issue 14,
item 4: "20 consecutive autopilot restarts re-accepted with no leak") and print what the
simulator kept: epochs, descriptors, threads and RSS after each re-accept.

Both ends are real processes: ``hitl-bridge sitl --listen tcpin://127.0.0.1:0 --speed max``
and, N times in turn, the autopilot: ``--peer standin`` (default) is ``hitl-bridge autopilot
--connect tcp://... --hover 0 --no-gcs`` (the stand-in on the ground, as PX4 SITL connects);
``--peer bare`` is a PX4-like pymavlink process (a HEARTBEAT, then HIL_ACTUATOR_CONTROLS with
zero outputs answering each HIL_SENSOR, as PX4 disarmed), which starts in about a second
where the stand-in loads its compiled kernels first (minutes on a loaded machine). Each
autopilot is SIGKILLed once the simulator has logged its lockstep (the "first
HIL_ACTUATOR_CONTROLS" of that epoch): the simulator must see the connection go, pause the
plant, and accept the next one as a new epoch (time from 0). Every wait is an event of the
run with a ceiling (600 s for a cold numba cache). Descriptors and threads come from
/proc/PID of the simulator, RSS from /proc/PID/status; the first sample is taken after the
first epoch (its imports and kernels loaded), the last after epoch N.

Usage: ``python scripts/restart_autopilots.py [-n 20] [--peer standin|bare] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from typing import Any

PY = sys.executable


BARE_PEER = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as m
port = int(sys.argv[1])
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=0.5); break
    except OSError:
        time.sleep(0.01)
s.settimeout(None)  # blocking: a loaded simulator may take seconds for its first frame
s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
mav = m.MAVLink(None, 1, 1)
s.sendall(m.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3).pack(mav))
mav.robust_parsing = True
while True:
    data = s.recv(65536)
    if not data:
        break
    for msg in mav.parse_buffer(data) or []:
        if msg.get_msgId() == 107:
            s.sendall(m.MAVLink_hil_actuator_controls_message(
                msg.time_usec, [0.0] * 16, 0, 1).pack(mav))
"""


def proc_status(pid: int) -> dict[str, float]:
    """Descriptors, threads and RSS (MB) of process ``pid``."""
    status = open(f"/proc/{pid}/status").read()
    rss = int(re.search(r"VmRSS:\s+(\d+)", status).group(1)) / 1024.0  # type: ignore[union-attr]
    threads = int(re.search(r"Threads:\s+(\d+)", status).group(1))  # type: ignore[union-attr]
    return {"fds": len(os.listdir(f"/proc/{pid}/fd")), "threads": threads, "rss_mb": rss}


def _reader(stream: Any, lines: queue.Queue[str]) -> None:
    for line in stream:
        lines.put(line.rstrip("\n"))


_SEEN: list[str] = []  # the simulator's output so far, for an error message


def _wait_line(lines: queue.Queue[str], pattern: str, timeout_s: float, what: str) -> str:
    deadline = time.monotonic() + timeout_s
    rx = re.compile(pattern)
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            tail = "\n  ".join(_SEEN[-6:])
            raise SystemExit(f"error: timed out waiting for {what}; the simulator's last "
                             f"lines:\n  {tail}")
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            continue
        _SEEN.append(line)
        if rx.search(line):
            return line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=20, help="autopilot restarts (default 20)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--peer", choices=("standin", "bare"), default="standin",
                    help="the autopilot restarted (default: the stand-in)")
    args = ap.parse_args()
    if not 1 <= args.n <= 10000:
        print("error: -n must be within 1..10000", file=sys.stderr)
        return 2
    sitl = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0",
         "--speed", "max", "--prelock-speed", "0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=_reader, args=(sitl.stdout, lines), daemon=True).start()
    samples: list[dict[str, float]] = []
    try:
        port = int(re.search(r"port (\d+)", _wait_line(  # type: ignore[union-attr]
            lines, r"port \d+", 600, "the simulator's port")).group(1))
        for i in range(1, args.n + 1):
            argv = ([PY, "-c", BARE_PEER, str(port)] if args.peer == "bare" else
                    [PY, "-m", "hitl_bridge", "autopilot", "--connect",
                     f"tcp://127.0.0.1:{port}", "--hover", "0", "--no-gcs"])
            peer = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            try:
                _wait_line(lines, rf"epoch {i} starts", 600, f"epoch {i}")
                _wait_line(lines, r"first HIL_ACTUATOR_CONTROLS", 600, f"the lock of epoch {i}")
            finally:
                peer.send_signal(signal.SIGKILL)
                peer.wait(timeout=30)
            _wait_line(lines, rf"peer gone .*epoch {i}\)", 60, f"the end of epoch {i}")
            samples.append({"epoch": i, **proc_status(sitl.pid)})
            s = samples[-1]
            if not args.json:
                print(f"epoch {i:3d}: fds {s['fds']:.0f}, threads {s['threads']:.0f}, "
                      f"RSS {s['rss_mb']:.1f} MB", flush=True)
        sitl.send_signal(signal.SIGTERM)
        sitl.wait(timeout=60)
    finally:
        if sitl.poll() is None:
            sitl.kill()
            sitl.wait(timeout=30)
    first, last = samples[0], samples[-1]
    figures = {
        "peer": args.peer, "restarts": args.n, "epochs_accepted": len(samples),
        "exit_code": sitl.returncode,
        "fds_first": first["fds"], "fds_last": last["fds"],
        "fds_max": max(s["fds"] for s in samples),
        "threads_first": first["threads"], "threads_last": last["threads"],
        "rss_mb_first": first["rss_mb"], "rss_mb_last": last["rss_mb"],
        "rss_mb_max": max(s["rss_mb"] for s in samples),
    }
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{len(samples)} of {args.n} restarts re-accepted; simulator exit "
              f"{sitl.returncode}; fds {first['fds']:.0f} -> {last['fds']:.0f} (max "
              f"{figures['fds_max']:.0f}), threads {first['threads']:.0f} -> "
              f"{last['threads']:.0f}, RSS {first['rss_mb']:.1f} -> {last['rss_mb']:.1f} MB "
              f"(max {figures['rss_mb_max']:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
