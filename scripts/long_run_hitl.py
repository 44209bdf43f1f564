"""A long real-time HITL run over a pseudo-terminal, with what it costs over time.

``hitl-bridge hitl --device PTY --duration D`` runs as a real process against this script,
which plays the flight controller's USB port (it drains the far end of an ``os.openpty`` pair,
as the realtime benchmark does). Every ``--sample`` seconds the bridge's resident memory is read
from /proc; at the end the bridge's own summary gives the steps, the lateness histogram (p50,
p99, max) and the missed deadlines. Printed:

* RSS at start (after the first sample), at the end, its growth and the largest sample;
* clock drift: simulated time against the wall time between the bridge's start and end lines
  (a real-time loop on absolute deadlines should not drift);
* missed deadlines and the lateness percentiles;
* a machine reference measured here: pymavlink's HIL_SENSOR pack time.

    .venv/bin/python scripts/long_run_hitl.py --duration 3600
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
import timeit
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def pack_reference_us() -> float:
    from pymavlink.dialects.v20 import common as m

    mav = m.MAVLink(None, 1, 51)
    msg = m.MAVLink_hil_sensor_message(1, *([0.1] * 13), 0x1FFF, 0)
    n = 2000
    return min(timeit.repeat(lambda: msg.pack(mav), number=n, repeat=5)) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=3600.0, metavar="S")
    ap.add_argument("--sample", type=float, default=30.0, metavar="S",
                    help="RSS sampling interval (s)")
    ap.add_argument("--json", metavar="PATH", help="write the figures here")
    args = ap.parse_args(argv)
    master, slave = os.openpty()
    tty.setraw(master)
    done = threading.Event()
    received = [0]

    def drain() -> None:
        while not done.is_set():
            if select.select([master], [], [], 0.05)[0]:
                try:
                    received[0] += len(os.read(master, 65536))
                except OSError:
                    return

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    summary = Path(tempfile.mkdtemp(prefix="long-hitl-")) / "summary.json"
    ref_us = pack_reference_us()
    cmd = [sys.executable, "-m", "hitl_bridge", "hitl", "--device", os.ttyname(slave),
           "--duration", repr(args.duration), "--summary-json", str(summary), "--gcs",
           "udpout://127.0.0.1:9"]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                         text=True)
    samples: list[tuple[float, float]] = []
    try:
        while p.poll() is None:
            try:
                samples.append((time.monotonic() - t0, rss_mb(p.pid)))
            except OSError:
                break
            try:
                p.wait(timeout=args.sample)
            except subprocess.TimeoutExpired:
                pass
    finally:
        if p.poll() is None:
            p.terminate()
            p.wait(timeout=30)
        wall = time.monotonic() - t0
        done.set()
        reader.join(timeout=2)
        os.close(master)
        os.close(slave)
    s = json.loads(summary.read_text())
    warm = [r for t, r in samples if t >= min(60.0, args.duration / 4)] or [r for _, r in samples]
    fig = {
        "duration_s": args.duration,
        "exit_code": p.returncode,
        "rss_mb_start": warm[0], "rss_mb_end": warm[-1], "rss_mb_max": max(warm),
        "rss_growth_mb": warm[-1] - warm[0],
        "sim_time_s": s.get("sim_time_s"), "process_wall_s": wall,
        "summary": {k: v for k, v in s.items() if k not in ("link", "forward")},
        "link_dropped": {k: s.get("link", {}).get(k) for k in ("dropped", "full", "write_stalls")},
        "bytes_to_fc": received[0],
        "pymavlink_hil_sensor_pack_us": ref_us,
    }
    print(json.dumps(fig, indent=1, default=str))
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1, default=str))
    return 0 if p.returncode == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
