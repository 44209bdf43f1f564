"""SITL lockstep bridge in one process: order and time of the HIL stream, one plant step per
actuator message, pre-lock pacing, the timeout policy, bad actuator values, link noise,
ground-station forwarding, and the in-process loopback's determinism."""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np
import plant_fixtures
import pytest
from net_helpers import memory_url
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.forward import NEVER_FORWARDED
from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.experiments.loopback import build_autopilot, build_plant, run_loopback
from hitl_bridge.mavlink.hil import (
    HIL_ACTUATOR_CONTROLS,
    HIL_SENSOR,
    HIL_STATE_QUATERNION,
    encode_hil_actuator_controls,
)
from hitl_bridge.mavlink.mav import MavEndpoint
from hitl_bridge.mavlink.mavfile import TransportMavfile
from hitl_bridge.mavlink.transport import memory_pair
from hitl_bridge.sim.plant import Plant
from hitl_bridge.standin.autopilot_peer import AutopilotPeer

DT_US = 4000


def bridge_and_peer(plant: Plant | None = None, **kw: Any) -> Any:
    plant = plant if plant is not None else plant_fixtures.plant()
    a, b = memory_pair("t", max_bytes=1 << 24)
    bridge = SimBridge(plant, a, status_interval_s=1e9, **kw)
    peer = MavEndpoint(b, 1, 1)
    return plant, bridge, peer


def hello(peer: MavEndpoint) -> None:
    peer.send(mavlink2.MAVLink_heartbeat_message(22, 12, 0, 0, 0, 3))


def sensors(peer: MavEndpoint, timeout_s: float = 0.0) -> list[int]:
    return [int(f.unpack()[0]) for f in peer.recv_frames(timeout_s) if f.msg_id == HIL_SENSOR.id]


def answer(peer: MavEndpoint, t_us: int, controls=None, armed=True) -> None:  # type: ignore[no-untyped-def]
    c = np.zeros(16) if controls is None else controls
    peer.send(encode_hil_actuator_controls(t_us, c, armed))


def lock(bridge: SimBridge, peer: MavEndpoint) -> int:
    """Hello, tick 0, answer it: the bridge is locked at tick 1."""
    bridge.service(0.0)
    hello(peer)
    bridge.service(0.0)
    (t0,) = sensors(peer)
    answer(peer, t0)
    bridge.service(0.0)
    return t0


def test_lockstep_time_is_tick_times_dt_and_one_step_per_actuator_message() -> None:
    plant, bridge, peer = bridge_and_peer()
    times = [lock(bridge, peer)]
    for _ in range(200):
        (t,) = sensors(peer)
        times.append(t)
        answer(peer, t)
        assert bridge.service(0.0) == 1
    assert times == [k * DT_US for k in range(201)]  # integer time, exact
    assert plant.tick == 201 and bridge.counters.steps == 201
    assert bridge.counters.actuator_in == 201 and bridge.counters.prelock_steps == 0
    # two answers in one read: the first steps, the second finds no tick awaiting it
    (t,) = sensors(peer)
    answer(peer, t)
    answer(peer, t)
    bridge.service(0.0)
    assert plant.tick == 202 and bridge.counters.actuator_unexpected == 1
    # an answer stamped with another time still counts as the tick's answer (counted)
    assert sensors(peer) == [202 * DT_US]
    answer(peer, 0)
    bridge.service(0.0)
    assert plant.tick == 203 and bridge.counters.actuator_time_mismatch == 1


def test_prelock_pacing_is_no_faster_than_real_time() -> None:
    """Before the first actuator message the bridge steps at the wall-clock rate (PX4 boots
    on these sensors). Lower bound only: the schedule is absolute, so N ticks cannot go out
    in less than (N - 1) periods, however fast the machine."""
    plant, bridge, peer = bridge_and_peer()
    bridge.service(0.0)
    hello(peer)
    got: list[int] = []
    t0 = time.monotonic()
    while len(got) < 20:
        bridge.service(0.01)
        got += sensors(peer)
    wall = time.monotonic() - t0
    assert got == [k * DT_US for k in range(20)]
    assert wall >= 19 * DT_US * 1e-6
    assert bridge.counters.prelock_steps == 19 and not bridge.locked
    answer(peer, got[-1])  # the first answer locks: one step, and the next tick at once
    bridge.service(0.0)
    assert bridge.locked and plant.tick == 20
    assert sensors(peer) == [20 * DT_US]

def test_prelock_hold_waits_for_a_slow_peer_at_tick_0() -> None:
    """``prelock_speed=0``: the hello and tick 0 wait for the peer however long it takes to
    start (here 0.3 s of silence before its first frame and 0.3 s more before its answer,
    75 ticks of PX4's pacing), so the lock tick is 0 by protocol: no zero-input step, tick 0
    sent once, the wait counted as a timeout."""
    plant, bridge, peer = bridge_and_peer(prelock_speed=0, timeout_s=0.1)
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:  # connected, silent: no tick goes out
        bridge.service(0.02)
    assert sensors(peer) == [] and plant.tick == 0
    hello(peer)
    bridge.service(0.0)
    assert sensors(peer) == [0]
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:  # tick 0 out, no answer yet: held, not resent
        bridge.service(0.02)
    assert sensors(peer) == [] and plant.tick == 0 and bridge.counters.timeouts >= 1
    answer(peer, 0)
    bridge.service(0.0)
    assert bridge.locked and plant.tick == 1 and bridge.counters.prelock_steps == 0
    assert sensors(peer) == [DT_US]


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf")])
def test_prelock_speed_must_be_finite_and_not_negative(bad: float) -> None:
    with pytest.raises(ValueError, match="prelock_speed"):
        bridge_and_peer(prelock_speed=bad)



def test_timeout_pauses_the_plant_and_does_not_resend(caplog: pytest.LogCaptureFixture) -> None:
    plant, bridge, peer = bridge_and_peer(timeout_s=0.05)
    lock(bridge, peer)
    assert sensors(peer) == [DT_US]
    caplog.set_level(logging.WARNING, "hitl_bridge.bridge.lockstep")
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:
        bridge.service(0.02)
    assert bridge.counters.timeouts >= 2  # 0.3 s of silence, 0.05 s bound
    assert sensors(peer) == [] and plant.tick == 1  # paused, nothing resent
    assert sum("no HIL_ACTUATOR_CONTROLS" in r.message for r in caplog.records) == 1
    answer(peer, DT_US)  # the late answer resumes the lockstep where it stopped
    bridge.service(0.0)
    assert plant.tick == 2 and sensors(peer) == [2 * DT_US]


def test_nan_and_out_of_range_actuators_are_held_or_clamped_and_reported_once(
        caplog: pytest.LogCaptureFixture) -> None:
    plant, bridge, peer = bridge_and_peer()
    lock(bridge, peer)
    caplog.set_level(logging.WARNING, "hitl_bridge.core.outputs")
    good = np.zeros(16)
    good[:4] = 0.3
    t = sensors(peer)[0]
    answer(peer, t, good)
    bridge.service(0.0)
    for _ in range(3):
        bad = good.copy()
        bad[0] = math.nan
        bad[1] = 1.7
        (t,) = sensors(peer)
        answer(peer, t, bad)
        bridge.service(0.0)
    cm = bridge.channel_map
    assert cm.counters.nonfinite == 3 and cm.counters.clamped == 3
    # lift_1 held at its last valid value (0.3 as float32 on the wire), lift_2 clamped to 1
    np.testing.assert_array_equal(cm._last[:2], [np.float32(0.3), 1.0])
    assert np.all(np.isfinite(plant.x))
    warnings = [r for r in caplog.records if "output map" in r.message]
    assert len(warnings) == 2  # one per (kind, channel), not one per message


def test_link_noise_is_counted_and_never_stops_the_lockstep() -> None:
    """Random bytes, truncated and corrupted frames between the valid ones, both ways."""
    rng = np.random.default_rng(7)
    plant, bridge, peer = bridge_and_peer()
    lock(bridge, peer)
    n_ticks = 25000
    junk_frames = 0
    for _ in range(n_ticks):
        ts = sensors(peer)
        assert len(ts) == 1
        good = HIL_ACTUATOR_CONTROLS.unpacker.pack(ts[0], 1, *([0.1] * 16), 128)
        frame = peer.frame_payload(HIL_ACTUATOR_CONTROLS, good)
        kind = rng.integers(4)
        if kind == 0:
            noise = rng.integers(0, 256, rng.integers(1, 60), dtype=np.uint8).tobytes()
        elif kind == 1:
            noise = frame[: rng.integers(1, len(frame))]  # truncated
        elif kind == 2:
            bad = bytearray(frame)
            bad[rng.integers(1, len(bad))] ^= 1 << int(rng.integers(8))  # one flipped bit
            noise = bytes(bad)
        else:
            noise = bytes([0xFD]) + rng.integers(0, 256, 20, dtype=np.uint8).tobytes()
        junk_frames += 1
        peer.transport.send(noise + frame)
        bridge.service(0.0)
        # and noise into the autopilot's direction: the bridge's own output is untouched,
        # the peer's framer must skip it
        bridge.transport.send(rng.integers(0, 256, 30, dtype=np.uint8).tobytes())
    assert plant.tick == n_ticks + 1  # every valid answer stepped the plant exactly once
    c = bridge.transport.counters
    assert c.garbage_bytes > 0 and c.bad_crc + c.unknown_ids > 0
    assert bridge.counters.actuator_in == n_ticks + 1
    assert peer.counters.garbage_bytes > 0


def test_ground_station_sees_heartbeats_and_reaches_the_autopilot() -> None:
    """A pymavlink ground station (on an in-memory link: the forwarding is tested, not a
    socket): the autopilot's HEARTBEAT arrives through the bridge, its COMMAND_LONG reaches
    the autopilot; no HIL message and no SETUP_SIGNING crosses."""
    url = memory_url("forwarded-gcs")
    gcs = TransportMavfile(url)
    plant = build_plant(seed=0)
    ap = build_autopilot(hover_alt_m=2.0, estimator="ideal")
    a, b = memory_pair("fwd")
    bridge = SimBridge(plant, a, gcs=[url], status_interval_s=1e9)
    peer = AutopilotPeer(ap, b)
    seen: list[str] = []
    try:
        for _ in range(50):
            bridge.service(0.0)
            peer.service(0.0)
        deadline = time.monotonic() + 2.0
        while "HEARTBEAT" not in seen and time.monotonic() < deadline:
            m = gcs.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                seen.append(m.get_type())
        assert "HEARTBEAT" in seen
        gcs.mav.command_long_send(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0,
                                  0, 0, 0)
        gcs.mav.setup_signing_send(1, 1, bytes(32), 0)
        deadline = time.monotonic() + 2.0
        got: list[int] = []
        while mavlink2.MAVLINK_MSG_ID_COMMAND_LONG not in got and time.monotonic() < deadline:
            bridge.service(0.01)
            peer.service(0.0)
            got = [f.msg_id for f in peer.received]
        for _ in range(100):
            bridge.service(0.0)
            peer.service(0.0)
        assert mavlink2.MAVLINK_MSG_ID_COMMAND_LONG in got
        assert mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING not in [f.msg_id for f in peer.received]
        assert bridge.forwarder.counters.blocked >= 1
        while (m := gcs.recv_match(blocking=True, timeout=0.05)) is not None:
            seen.append(m.get_type())
        hil_names = {mavlink2.mavlink_map[i].msgname for i in NEVER_FORWARDED}
        assert not hil_names & set(seen)
        assert bridge.counters.sensor_out > 100  # the HIL traffic did flow meanwhile
    finally:
        bridge.close()
        peer.close()
        gcs.close()


def test_state_quaternion_at_the_interval_asked() -> None:
    """SET_MESSAGE_INTERVAL(115, 5000 us) at a 4000 us tick: on the tick grid, at 200 Hz on
    average (4 in every 5 ticks... as many as fit: 1 per 5000 us of sim time)."""
    plant, bridge, peer = bridge_and_peer()
    bridge.service(0.0)
    hello(peer)
    peer.send(mavlink2.MAVLink_command_long_message(
        0, 0, mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115.0, 5000.0, 0, 0, 0, 0, 0))
    bridge.service(0.0)
    n_state = 0
    acks = 0
    for _ in range(1000):
        for f in peer.recv_frames(0.0):
            if f.msg_id == HIL_SENSOR.id:
                answer(peer, int(f.unpack()[0]))
            elif f.msg_id == HIL_STATE_QUATERNION.id:
                n_state += 1
            elif f.msg_id == mavlink2.MAVLINK_MSG_ID_COMMAND_ACK:
                acks += 1
        bridge.service(0.0)
    sim_us = plant.time_us
    assert acks == 1
    assert abs(n_state - sim_us / 5000) <= 1  # one per interval, the first at tick 0


def test_in_process_loopback_is_deterministic_and_hovers() -> None:
    """Same seed, same bytes: the actuator stream hashes agree; and the RW hover holds 5 m
    (3 s after lift-off from the ground the climb to 5 m is still settling: 0.5 m; the ideal
    estimator sees truth quantised to 1e-7 deg / 1 mm / 1 cm/s)."""
    results = []
    for _ in range(2):
        plant = build_plant(seed=5)
        ap = build_autopilot(hover_alt_m=5.0, estimator="ideal")
        r = run_loopback(plant, ap, 3.0)
        results.append((r.summary["actuator_sha256"], r.summary["state_sha256"]))
    assert results[0] == results[1]
    assert r.summary["bridge"]["steps"] == 750 and r.summary["peer"]["sensors_in"] == 750
    np.testing.assert_allclose(-plant.x[2], 5.0, atol=0.5)
    np.testing.assert_allclose(plant.x[0:2], 0.0, atol=0.2)  # no horizontal drift


def test_truth_from_state_undoes_the_wire_units() -> None:
    """HIL_STATE_QUATERNION -> GroundTruth: quaternion and rates float32-exact, position
    within the 1e-7 deg (1.1 cm) lat/lon and 1 mm alt quantisation, velocity within 1 cm/s."""
    from hitl_bridge.mavlink.hil import hil_state_quaternion_frame
    from hitl_bridge.mavlink.mav import Framer
    from hitl_bridge.standin.autopilot_peer import truth_from_state

    plant = plant_fixtures.plant()
    plant.reset(pos_ned_m=(120.0, -45.0, -150.0), euler_rad=(0.1, -0.2, 2.0),
                vel_b_m_s=(20.0, 1.0, -0.5), omega_frd_rad_s=(0.1, 0.2, -0.3))
    truth = plant.truth()
    buf = np.zeros(128, dtype=np.uint8)
    end = hil_state_quaternion_frame(plant.truth_snapshot(), truth, buf, 0, 0, 1, 1)
    (f,) = Framer().feed(buf[:end].tobytes())
    home = plant.sim.home
    got = truth_from_state(f, (home.lat_deg, home.lon_deg, home.alt_msl_m))
    np.testing.assert_allclose(got.q_wxyz, truth.q_wxyz, atol=1e-7)  # float32
    np.testing.assert_allclose(got.omega_frd_rad_s, truth.omega_frd_rad_s, atol=1e-7)
    np.testing.assert_allclose(got.pos_ned_m, truth.pos_ned_m, atol=0.012)
    np.testing.assert_allclose(got.vel_ned_m_s, truth.vel_ned_m_s, atol=0.0051)
    assert got.time_us == truth.time_us


def test_truth_decoder_reuses_one_object_with_the_same_bits() -> None:
    """The per-tick fast path (one GroundTruth filled in place) gives exactly the fields of
    :func:`truth_from_state` (bit for bit: the closed loop must not change), frame after frame."""
    import dataclasses

    from hitl_bridge.mavlink.hil import hil_state_quaternion_frame
    from hitl_bridge.mavlink.mav import Framer
    from hitl_bridge.standin.autopilot_peer import TruthDecoder, truth_from_state

    plant = plant_fixtures.plant()
    home = plant.sim.home
    home3 = (home.lat_deg, home.lon_deg, home.alt_msl_m)
    buf = np.zeros(128, dtype=np.uint8)
    dec = TruthDecoder(home3)
    first = None
    for pos, euler in (((120.0, -45.0, -150.0), (0.1, -0.2, 2.0)),
                       ((-3.0, 7.0, -2.0), (-0.3, 0.05, -1.0))):
        plant.reset(pos_ned_m=pos, euler_rad=euler, vel_b_m_s=(20.0, 1.0, -0.5),
                    omega_frd_rad_s=(0.1, 0.2, -0.3))
        end = hil_state_quaternion_frame(plant.truth_snapshot(), plant.truth(), buf, 0, 0, 1, 1)
        (f,) = Framer().feed(buf[:end].tobytes())
        want, got = truth_from_state(f, home3), dec.decode(f)
        first = got if first is None else first
        assert got is first  # reused, not rebuilt
        for field in dataclasses.fields(want):
            w, g = getattr(want, field.name), getattr(got, field.name)
            if isinstance(w, np.ndarray):
                np.testing.assert_array_equal(g, w)  # exact: same arithmetic, same bits
                assert g.dtype == w.dtype and g.shape == w.shape
            else:
                assert g == w and type(g) is type(w), field.name
