"""HITL real-time scheduler over a real pseudo-terminal pair (os.openpty) at 250 Hz: every
step goes out, in order, with its sim time; a late step is caught up, not dropped; the latest
actuator command is applied; forwarding between the serial link and a UDP ground station."""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import numpy as np
import plant_fixtures
import pytest
from net_helpers import memory_url
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.realtime import LatenessHistogram, RealtimeBridge
from hitl_bridge.mavlink.hil import (
    HIL_SENSOR,
    encode_hil_actuator_controls,
)
from hitl_bridge.mavlink.mav import Framer, MavEndpoint
from hitl_bridge.mavlink.transport import memory_pair, open_transport
from hitl_bridge.sim.plant import Plant

DT_US = 4000


@pytest.mark.serial
def test_every_step_goes_out_in_order_and_a_late_step_is_caught_up() -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    gcs_url = memory_url("realtime-gcs")  # a ground-station link to forward to, no socket
    gcs = open_transport(gcs_url)
    plant = plant_fixtures.plant()
    plant.reset(on_ground=True)
    n_steps = 500  # 2 s at 250 Hz
    delayed_step = 200

    def late(k: int) -> None:
        if k == delayed_step:
            time.sleep(0.03)  # 7.5 periods: this step and the next ones start late

    bridge = RealtimeBridge(plant, f"serial://{os.ttyname(slave)}?baud=921600", on_step=late,
                            gcs=[gcs_url], status_interval_s=1e9)
    result: dict[str, object] = {}
    worker = threading.Thread(target=lambda: result.update(stats=bridge.run(n_steps * 0.004)))
    # the "flight controller" end: HIL_SENSOR in, one armed command with 0.6 throttle
    fc = MavEndpoint(memory_pair("unused")[0], 1, 1)  # only its framing is used
    framer = Framer()
    times: list[int] = []
    cmd = np.zeros(16)
    cmd[:4] = 0.6
    command = fc.pack(encode_hil_actuator_controls(0, cmd, True, lockstep=False))
    heartbeat = mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 4, 3).pack(fc.mav)
    worker.start()
    try:
        os.write(master, heartbeat + command)
        # an event ends the wait; the ceiling covers a cold numba cache compiling the plant
        deadline = time.monotonic() + 600.0
        while len(times) < n_steps and time.monotonic() < deadline:
            if select.select([master], [], [], 0.05)[0]:
                for f in framer.feed(os.read(master, 65536)):
                    if f.msg_id == HIL_SENSOR.id:
                        times.append(int(f.unpack()[0]))
    finally:
        worker.join(timeout=60)
        bridge.close()
        os.close(master)
        os.close(slave)
    assert not worker.is_alive()
    assert times == [k * DT_US for k in range(n_steps)]  # every step, in order, its sim time
    stats = result["stats"]
    assert stats.steps == n_steps  # type: ignore[attr-defined]
    assert stats.missed_deadlines >= 1  # type: ignore[attr-defined]  # the injected delay
    assert plant.tick == n_steps
    # the command was applied from its arrival on: the lift rotors spun up
    assert np.all(plant.rotor_speeds_rad_s[:4] > 100.0)
    assert bridge.counters.actuator_in == 1 and bridge.last_flags == 0
    # the flight controller's heartbeat reached the ground station, no HIL traffic did
    data = gcs.recv(1.0)
    ids = [f.msg_id for f in Framer().feed(data)]
    gcs.close()
    assert ids == [mavlink2.MAVLINK_MSG_ID_HEARTBEAT]
    assert bridge.forwarder.counters.to_gcs == 1


@pytest.mark.serial
def test_deadlines_are_absolute() -> None:
    """Step k is never started before start + k*dt (lower bound: deterministic), so N steps
    take at least (N - 1) periods whatever the load; the jitter record has N entries."""
    a, b = memory_pair("rt")
    plant = plant_fixtures.plant()
    bridge = RealtimeBridge(plant, a, status_interval_s=1e9)
    t0 = time.monotonic()
    stats = bridge.run(0.2)
    wall = time.monotonic() - t0
    bridge.close()
    assert stats.steps == 50 and plant.tick == 50
    assert wall >= 49 * DT_US * 1e-6
    assert stats.p50_us >= 0.0
    frames = MavEndpoint(b, 1, 1).recv_frames(0.0)
    assert [int(f.unpack()[0]) for f in frames if f.msg_id == HIL_SENSOR.id] == \
        [k * DT_US for k in range(50)]


@pytest.mark.serial
def test_a_flight_controller_that_stops_reading_costs_frames_not_real_time() -> None:
    """Nobody reads the far end of the pseudo-terminal: once the kernel's buffer is full
    (about 19 kB here) the bridge must drop each further frame whole (counted in ``full``)
    instead of waiting in the write, and what did go out must be whole frames. Before, a
    pyserial write waited up to 1 s per frame: the 4 s run took minutes and every write
    after the buffer filled timed out (the one-hour HITL run's 37 s stall)."""
    master, slave = os.openpty()
    tty.setraw(master)
    # with its sensors: full HIL_SENSOR frames (the calm, sensorless fixture's are 16 bytes)
    plant = Plant(plant_fixtures.vehicle(), plant_fixtures.sim(), np.random.default_rng(1))
    plant.reset(on_ground=True)
    bridge = RealtimeBridge(plant, f"serial://{os.ttyname(slave)}?baud=921600",
                            status_interval_s=1e9)
    try:
        stats = bridge.run(1000 * DT_US * 1e-6)  # 1,000 HIL_SENSOR frames, ~77 kB
        link = bridge.transport.counters
        assert stats.steps == 1000 and plant.tick == 1000
        assert link.full > 0 and link.dropped == link.full + link.write_stalls
        # the kernel moves what the pty took to the master's side on a worker thread: under
        # load that can come late and free some room once more (at most the line discipline's
        # 4 kB read buffer, N_TTY_BUF_SIZE, since nobody reads), so a frame or two may still
        # be taken in part; not one per frame after the buffer filled, as pyserial's wait did
        assert link.write_stalls <= 3
        got = b""
        deadline = time.monotonic() + 30.0  # the same worker delivers the bytes: wait on them
        while len(got) < link.bytes_out and time.monotonic() < deadline:
            if select.select([master], [], [], 0.1)[0]:
                got += os.read(master, 65536)
        while select.select([master], [], [], 0.0)[0]:
            got += os.read(master, 65536)
    finally:
        bridge.close()
        os.close(master)
        os.close(slave)
    # what was counted out arrived, plus at most the part of the frames that timed out
    # (pyserial does not say how much of one it wrote; a MAVLink 2 frame is <= 280 bytes)
    assert link.bytes_out <= len(got) < link.bytes_out + 280 * link.write_stalls + 1
    framer = Framer()
    frames = framer.feed(got)
    sensors = [(i, int(f.unpack()[0])) for i, f in enumerate(frames) if f.msg_id == HIL_SENSOR.id]
    sensor_times = [t for _, t in sensors]
    # the first frames, in order from tick 0, then the rest dropped whole; what the late room
    # let through after the first gap is at most those 4 kB (and a frame's slack for the
    # kernel's buffer chunks), still in order
    assert sensor_times[0] == 0 and all(t % DT_US == 0 for t in sensor_times)
    assert sensor_times == sorted(set(sensor_times))
    gap = next((i for k, (i, t) in enumerate(sensors) if t != k * DT_US), len(frames))
    assert sum(len(f.frame) for f in frames[gap:]) <= 4096 + 280
    assert 100 < len(sensor_times) < 1000
    assert framer.counters.bad_crc <= link.write_stalls


@pytest.mark.serial
def test_a_stall_is_reported_with_when_it_happened() -> None:
    """The summary lists the late starts over 50 ms with the time in the run they were due and
    what the step before spent: a sleep of 80 ms before step 100 makes the start due at
    0.400 s late by >= 80 ms, with a previous step shorter than that."""
    a, _b = memory_pair("rt-stall", max_bytes=1 << 22)
    plant = plant_fixtures.plant()

    def late(k: int) -> None:
        if k == 100:
            time.sleep(0.08)

    bridge = RealtimeBridge(plant, a, on_step=late, status_interval_s=1e9)
    bridge.run(150 * DT_US * 1e-6)
    stalls = bridge.summary()["stalls"]
    bridge.close()
    due = [s for s in stalls if s["at_s"] == 0.4]
    assert due and due[0]["late_ms"] >= 80.0
    # the previous step's own work is not what made it late (the sleep came after it):
    # step 100 starts at least 80 ms - 4 ms after step 99's work ended
    assert due[0]["prev_send_ms"] <= due[0]["prev_step_ms"] < due[0]["late_ms"]
    assert all(s["late_ms"] > RealtimeBridge.STALL_S * 1e3 for s in stalls)


def test_lateness_histogram_matches_numpy_in_fixed_memory() -> None:
    """Count and maximum exact; p50 and p99 equal numpy's (inverted_cdf, the order statistic)
    within the bin: 1 us below 2048 us, 0.55 % above; the counters do not grow with the
    number of values (a HITL run without --duration used to allocate 1e9 s x 250 Hz x 8 B =
    1.82 TiB at start-up)."""
    rng = np.random.default_rng(7)
    values = np.concatenate([rng.gamma(2.0, 40.0, 200_000),  # a healthy loop, tens of us
                             rng.uniform(4000.0, 30_000.0, 3000),  # missed deadlines
                             [1.5e6, 0.0]])
    rng.shuffle(values)
    h = LatenessHistogram()
    size = len(h.counts)
    for v in values:
        h.add(float(v))
    assert len(h.counts) == size == 5889
    assert h.n == values.size and h.max_us == values.max()
    for q in (0.5, 0.99, 0.999, 1.0):
        ref = float(np.percentile(values, 100 * q, method="inverted_cdf"))
        tol = 1.0 if ref < h.LINEAR_US else 0.0055 * ref
        assert abs(h.quantile(q) - ref) <= tol, (q, h.quantile(q), ref)
    assert LatenessHistogram().quantile(0.5) == 0.0


def test_run_without_duration_ends_on_stop() -> None:
    """``run(None)``: no end but ``stop()``, nothing allocated for the length of the run."""
    a, b = memory_pair("rt-forever")
    plant = plant_fixtures.plant()
    bridge = RealtimeBridge(plant, a, status_interval_s=1e9)
    stats = bridge.run(None, stop=lambda: plant.tick >= 25)
    bridge.close()
    b.close()
    assert stats.steps == 25 == plant.tick
    assert stats.p50_us <= stats.p99_us <= stats.max_us
