"""Fire N fuzzed frames into each listening link of real hitl-bridge processes (issue 14,
item 4) and print what they survived.

Links, each a subprocess of this script:

* ``sitl``: ``hitl-bridge sitl`` over TCP; this script is PX4 (the lockstep is answered
  between the fuzz, so the plant keeps stepping while it is fuzzed);
* ``peer``: ``hitl-bridge autopilot`` (the stand-in) over TCP; this script is the simulator;
* ``gcs``: the same stand-in's ground-station UDP port; this script is QGroundControl (paced:
  every 100 frames a GET_MESSAGE_INTERVAL must be answered before it goes on, so that few
  datagrams are lost to a full socket buffer; the kernel's drop counter of that socket is
  printed);
* ``hitl``: ``hitl-bridge hitl`` on a pseudo-terminal (``os.openpty``); this script is the
  flight controller.

The frames: 3 in 4 are CRC-valid frames of every message id the link's handlers act on, packed
by pymavlink, with extreme values (:mod:`hitl_bridge.experiments.fuzz`: each field in turn, then all
at once, cycled); 1 in 4 is garbage (random bytes, a mutated or truncated valid frame, a
huge length field). Printed per link: frames sent, wall time, the process still serving after
the fuzz (a normal exchange) and its exit code at SIGTERM, the link's framing rejections (bad
CRC, unknown ids, garbage bytes), the field refusals (bad fields), RSS before and after. The
machine reference is pymavlink's pack time of a HIL_SENSOR, measured in the same run.

Usage: ``python scripts/fuzz_links.py [-n 1000000] [--links sitl,peer,gcs,hitl] [--seed 1]``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import timeit
import tty
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.experiments import fuzz
from hitl_bridge.mavlink.mav import Framer, RawFrame

M = mavlink2
PY = sys.executable
ROOT = Path(__file__).resolve().parents[1]
ID_SENSOR = M.MAVLINK_MSG_ID_HIL_SENSOR
ID_ACT = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
BATCH = 200  #: fuzz chunks per write
PROBE_ID = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
FLUSH = bytes(300)  #: ends any incomplete candidate a huge length field opened (< 280 bytes)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


class Stream:
    """The fuzz chunks: extreme-value frames of ``cases`` in order (cycled) and garbage."""

    def __init__(self, cases: list[tuple[int, fuzz.Case]], seed: int, sysid: int = 1,
                 compid: int = 1) -> None:
        self.cases = cases
        self.rng = random.Random(seed)
        self.mav = M.MAVLink(None, sysid, compid)
        self.i = 0
        self.valid = 0
        self.garbage = 0
        self.bytes = 0
        self._last = b""

    def chunks(self, n: int, t_us: int | None = None) -> Iterator[bytes]:
        """``n`` chunks; HIL_SENSOR/HIL_GPS/HIL_STATE times set to ``t_us`` unless that is the
        field fuzzed (the stand-in checks its clock)."""
        for _ in range(n):
            if self._last and self.rng.random() < 0.25:
                out = fuzz.garbage(self.rng, self._last)
                self.garbage += 1
            else:
                mid, case = self.cases[self.i % len(self.cases)]
                self.i += 1
                values = case.values
                if t_us is not None and "time_usec" in values and not case.label.startswith(
                        (f"{case.cls.msgname}.time_usec", f"{case.cls.msgname}.*")):
                    values = dict(values, time_usec=t_us)
                out = fuzz.pack(self.mav, case.cls(**values))
                self._last = out
                self.valid += 1
            self.bytes += len(out)
            yield out

    @property
    def sent(self) -> int:
        return self.valid + self.garbage


def _read_line(proc: subprocess.Popen[str], key: str, timeout_s: float = 600.0) -> str:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if key in line:
            return line
        if not line and proc.poll() is not None:
            break
    raise RuntimeError(f"no line with {key!r} from {proc.args}")


def _stop(proc: subprocess.Popen[str]) -> tuple[int, str]:
    proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        return -9, out
    return proc.returncode, out


class FrameReader:
    """Frames from a socket or fd (this script's side of a link), CRC-checked."""

    def __init__(self) -> None:
        self.framer = Framer()

    def feed(self, data: bytes) -> list[RawFrame]:
        return self.framer.feed(data)


def _time_us(f: RawFrame) -> int:
    return int(struct.unpack_from("<Q", f.payload)[0])


# --------------------------------------------------------------------------- sitl over TCP
def fuzz_sitl(n: int, seed: int, workdir: Path) -> dict[str, Any]:
    summary = workdir / "sitl.json"
    err = (workdir / "sitl.err").open("w")
    proc = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0", "--prelock-speed",
         "0", "--timeout", "30", "--summary-json", str(summary)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=err, text=True)
    line = _read_line(proc, "(port ")
    port = int(line.split("(port ")[1].split(")")[0])
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    mav = M.MAVLink(None, 1, 1)
    reader = FrameReader()
    s.sendall(fuzz.pack(mav, M.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3)))

    def next_sensor() -> int:
        while True:
            data = s.recv(1 << 20)
            if not data:
                raise RuntimeError("sitl closed the link")
            times = [_time_us(f) for f in reader.feed(data) if f.msg_id == ID_SENSOR]
            if times:
                return times[-1]

    def answer(t: int) -> bytes:
        return fuzz.pack(mav, M.MAVLink_hil_actuator_controls_message(t, [0.0] * 16, 0, 1))

    def steps(k: int) -> int:
        t = 0
        for _ in range(k):
            t = next_sensor()
            s.sendall(answer(t))
        return t

    steps(250)
    rss0 = rss_mb(proc.pid)
    stream = Stream(fuzz.all_cases(list(fuzz.sim_bases().items())), seed)
    t0 = time.perf_counter()
    t = next_sensor()
    while stream.sent < n:
        s.sendall(b"".join(stream.chunks(min(BATCH, n - stream.sent))) + FLUSH + answer(t))
        t = next_sensor()
    wall = time.perf_counter() - t0
    s.sendall(answer(t))
    steps(250)  # still serves: the lockstep goes on
    rss1 = rss_mb(proc.pid)
    alive = proc.poll() is None
    rc, _ = _stop(proc)
    s.close()
    got = json.loads(summary.read_text())
    lk = got["link"]
    return dict(link="sitl (TCP)", sent=stream.sent, valid=stream.valid,
                garbage=stream.garbage, bytes=stream.bytes, wall_s=wall, alive=alive, rc=rc,
                frames_in=lk["frames_in"], bad_crc=lk["bad_crc"], unknown_ids=lk["unknown_ids"],
                garbage_bytes=lk["garbage_bytes"], bad_fields=got["bad_fields"]["bad"],
                by_field=got["bad_fields"]["by_field"], rss0=rss0, rss1=rss1,
                extra=dict(steps=got["bridge"]["steps"],
                           actuator_time_mismatch=got["bridge"]["actuator_time_mismatch"],
                           clamped=got["outputs"]["clamped"],
                           nonfinite=got["outputs"]["nonfinite"]))


# --------------------------------------------------------------------------- the stand-in
def _udp_drops(port: int) -> int:
    """The kernel's drop counter of the UDP socket bound to local ``port`` (/proc/net/udp)."""
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        cols = line.split()
        if int(cols[1].split(":")[1], 16) == port:
            return int(cols[-1])
    return -1


def fuzz_standin(n: int, seed: int, workdir: Path, do_peer: bool, do_gcs: bool
                 ) -> list[dict[str, Any]]:
    lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    lst.bind(("127.0.0.1", 0))
    lst.listen(1)
    gsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gsock.bind(("127.0.0.1", 0))
    err = (workdir / "autopilot.err").open("w")
    proc = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "autopilot", "--connect",
         f"tcp://127.0.0.1:{lst.getsockname()[1]}", "--gcs",
         f"udpout://127.0.0.1:{gsock.getsockname()[1]}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=err, text=True)
    lst.settimeout(600)  # the stand-in warms its compiled kernels up first (slow when loaded)
    s, _ = lst.accept()
    s.settimeout(30)
    mav = M.MAVLink(None, 1, 51)
    reader = FrameReader()
    out: list[dict[str, Any]] = []

    def tick(t: int, prefix: bytes = b"") -> None:
        """Send ``prefix`` and a normal HIL_SENSOR at ``t``; wait for its answer."""
        s.sendall(prefix + fuzz.pack(mav, M.mavlink_map[ID_SENSOR](**fuzz.sensor_base(t))))
        while True:
            data = s.recv(1 << 20)
            if not data:
                raise RuntimeError("the autopilot closed the link")
            if any(f.msg_id == ID_ACT and _time_us(f) == t for f in reader.feed(data)):
                return

    t = 0
    for _ in range(250):
        t += 4000
        tick(t)
    rss0 = rss_mb(proc.pid)
    if do_peer:
        stream = Stream(fuzz.all_cases(list(fuzz.peer_bases(0).items())), seed, 1, 51)
        t0 = time.perf_counter()
        while stream.sent < n:
            t += 4000
            tick(t, b"".join(stream.chunks(min(BATCH, n - stream.sent), t)) + FLUSH)
        wall = time.perf_counter() - t0
        for _ in range(250):
            t += 4000
            tick(t)  # still serves
        out.append(dict(link="stand-in peer (TCP)", sent=stream.sent, valid=stream.valid,
                        garbage=stream.garbage, bytes=stream.bytes, wall_s=wall,
                        rss0=rss0, rss1=rss_mb(proc.pid)))
    if do_gcs:
        gsock.settimeout(30)
        gmav = M.MAVLink(None, 255, 190)
        greader = FrameReader()
        _, addr = gsock.recvfrom(65536)  # its first heartbeat: where it listens
        rss_g0 = rss_mb(proc.pid)
        stream = Stream(fuzz.all_cases(fuzz.gcs_bases()), seed + 1, 255, 190)
        # GET_MESSAGE_INTERVAL of LOCAL_POSITION_NED: its MESSAGE_INTERVAL answer comes only
        # from this probe (the fuzz asks for ATTITUDE's or ids that are not streamed)
        probe = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                               float(PROBE_ID), 0, 0, 0, 0, 0, 0)
        t0 = time.perf_counter()

        def synced() -> None:
            gsock.sendto(fuzz.pack(gmav, probe), addr)
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                data, _ = gsock.recvfrom(65536)
                for f in greader.feed(data):
                    if f.msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL and f.unpack()[1] \
                            == PROBE_ID:
                        return
            raise RuntimeError("the ground-station server stopped answering")

        while stream.sent < n:
            for _ in range(5):  # 5 datagrams of 20 chunks, then a probe
                k = min(20, n - stream.sent)
                if k <= 0:
                    break
                gsock.sendto(b"".join(stream.chunks(k)) + FLUSH, addr)
            synced()
        wall = time.perf_counter() - t0
        synced()  # still serves
        drops = _udp_drops(addr[1])
        out.append(dict(link="stand-in GCS (UDP)", sent=stream.sent, valid=stream.valid,
                        garbage=stream.garbage, bytes=stream.bytes, wall_s=wall,
                        rss0=rss_g0, rss1=rss_mb(proc.pid), extra=dict(udp_drops=drops)))
    t += 4000
    tick(t)  # the simulator link still serves after the ground station's fuzz
    alive = proc.poll() is None
    rc, text = _stop(proc)
    s.close()
    last = [ln for ln in text.splitlines() if ln.startswith("autopilot: ")][-1]
    # "... bad fields F, bad frames B" (peer and GCS links together)
    fields = int(last.split("bad fields ")[1].split(",")[0])
    frames = int(last.split("bad frames ")[1])
    for r in out:
        r.update(alive=alive, rc=rc, process_bad_fields=fields, process_bad_frames=frames)
    return out


# --------------------------------------------------------------------------- hitl on a pty
def fuzz_hitl(n: int, seed: int, workdir: Path) -> dict[str, Any]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    gsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gsock.bind(("127.0.0.1", 0))
    gsock.settimeout(0.2)
    summary = workdir / "hitl.json"
    err = (workdir / "hitl.err").open("w")
    proc = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "hitl", "--device", os.ttyname(slave), "--duration", "36000",
         "--summary-json", str(summary), "--gcs", f"udpout://127.0.0.1:{gsock.getsockname()[1]}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=err, text=True)
    sensors = [0]
    stop = threading.Event()
    reader = FrameReader()

    def drain() -> None:  # the flight controller reads what the bridge sends
        while not stop.is_set():
            r, _, _ = select.select([master], [], [], 0.1)
            if r:
                sensors[0] += sum(f.msg_id == ID_SENSOR for f in reader.feed(os.read(master,
                                                                                   1 << 16)))

    def drain_gcs() -> None:  # and the ground station what it forwards
        while not stop.is_set():
            try:
                gsock.recv(65536)
            except OSError:
                pass

    threads = [threading.Thread(target=drain, daemon=True),
               threading.Thread(target=drain_gcs, daemon=True)]
    for th in threads:
        th.start()
    _read_line(proc, "hitl: ")
    deadline = time.monotonic() + 120
    while sensors[0] < 250:  # one second of real time: started, streaming
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError("hitl did not stream HIL_SENSOR")
        time.sleep(0.05)
    rss0 = rss_mb(proc.pid)
    mav = M.MAVLink(None, 1, 1)
    stream = Stream(fuzz.all_cases(list(fuzz.sim_bases().items())), seed + 2)
    t0 = time.perf_counter()
    while stream.sent < n:
        os.write(master, b"".join(stream.chunks(min(BATCH, n - stream.sent))) + FLUSH)
    wall = time.perf_counter() - t0
    s0 = sensors[0]
    cmd = fuzz.pack(mav, M.MAVLink_hil_actuator_controls_message(0, [0.6] * 4 + [0.0] * 12,
                                                                  128, 15))
    os.write(master, cmd)
    time.sleep(1.0)
    streaming = sensors[0] - s0  # HIL_SENSOR in the second after the fuzz (250 expected)
    rss1 = rss_mb(proc.pid)
    alive = proc.poll() is None
    rc, _ = _stop(proc)
    stop.set()
    for th in threads:
        th.join(timeout=5)
    os.close(master)
    os.close(slave)
    gsock.close()
    got = json.loads(summary.read_text())
    lk = got["link"]
    return dict(link="hitl (pty)", sent=stream.sent, valid=stream.valid,
                garbage=stream.garbage, bytes=stream.bytes, wall_s=wall, alive=alive, rc=rc,
                frames_in=lk["frames_in"], bad_crc=lk["bad_crc"], unknown_ids=lk["unknown_ids"],
                garbage_bytes=lk["garbage_bytes"], bad_fields=got["bad_fields"]["bad"],
                by_field=got["bad_fields"]["by_field"], rss0=rss0, rss1=rss1,
                extra=dict(sensors_in_the_second_after=streaming,
                           actuator_in=got["bridge"]["actuator_in"],
                           missed_deadlines=got["missed_deadlines"]))


# --------------------------------------------------------------------------- report
def machine_reference() -> str:
    mav = M.MAVLink(None, 1, 51)
    msg = M.mavlink_map[ID_SENSOR](**fuzz.sensor_base(4000))
    runs = timeit.repeat(lambda: msg.pack(mav), number=2000, repeat=7)
    return (f"pymavlink HIL_SENSOR pack: {min(runs) / 2000 * 1e6:.1f} us "
            f"(best of 7 x 2000), {os.cpu_count()} CPUs, Python {sys.version.split()[0]}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-n", type=int, default=1_000_000, help="frames per link")
    ap.add_argument("--links", default="sitl,peer,gcs,hitl")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workdir", type=Path, help="keep the processes' stderr and summaries here")
    args = ap.parse_args()
    links = set(args.links.split(","))
    ref = machine_reference()
    print(ref, flush=True)
    results: list[dict[str, Any]] = []
    t_all = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="fuzz_links_") as tmp:
        work = args.workdir or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        if "sitl" in links:
            results.append(fuzz_sitl(args.n, args.seed, work))
            print(json.dumps(results[-1]), flush=True)
        if links & {"peer", "gcs"}:
            results += fuzz_standin(args.n, args.seed, work, "peer" in links, "gcs" in links)
            print(json.dumps(results[-1]), flush=True)
        if "hitl" in links:
            results.append(fuzz_hitl(args.n, args.seed, work))
            print(json.dumps(results[-1]), flush=True)
    print()
    print(ref)
    print(f"total wall time {time.perf_counter() - t_all:.0f} s, N = {args.n} per link")
    crashes = 0
    for r in results:
        ok = r["alive"] and r["rc"] == 0
        crashes += not ok
        line = (f"{r['link']:<22} sent {r['sent']:>9} ({r['valid']} CRC-valid extreme, "
                f"{r['garbage']} garbage, {r['bytes'] / 1e6:.1f} MB) in {r['wall_s']:.0f} s; "
                f"{'served on, exit 0' if ok else 'CRASH/HANG: rc ' + str(r['rc'])}; ")
        if "frames_in" in r:
            line += (f"frames in {r['frames_in']}, bad CRC {r['bad_crc']}, unknown ids "
                     f"{r['unknown_ids']}, garbage bytes {r['garbage_bytes']}, bad fields "
                     f"{r['bad_fields']}; ")
        else:
            line += (f"process total: bad fields {r['process_bad_fields']}, bad frames "
                     f"{r['process_bad_frames']}; ")
        line += f"RSS {r['rss0']:.1f} -> {r['rss1']:.1f} MB {r.get('extra', '')}"
        print(line)
    print(f"crashes: {crashes}")
    return 1 if crashes else 0


if __name__ == "__main__":
    sys.exit(main())
