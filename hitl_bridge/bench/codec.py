"""Codec benchmark: microseconds per HIL message on pymavlink's paths and on the fast path.

The fast path is one compiled (numba) call per message that packs and frames it into the
endpoint's buffer (:mod:`hitl_bridge.mavlink.hil`, :mod:`hitl_bridge.mavlink.battery_link`),
and on the receiving side one compiled scan per read (:class:`Framer`) and one compiled parse
per message into preallocated arrays. ``codec_pack_<message>_us`` against
``codec_pack_<message>_pymavlink_us`` (the reference message built and packed by pymavlink) is
measured for each of the five messages of the simulator link, in the same run; their ratios
are in :data:`hitl_bridge.bench.RATIOS`. ``msg.pack(mav)`` builds a header object and
bytearrays per frame;
``mav.hil_sensor_encode(...)`` adds only the constructor; ``parse_buffer`` goes through
``parse_char``/``decode`` (slicing, a message object, a header object). ``robust_parsing=True``
costs nothing measurable on clean input and is required on noisy input (without it
``parse_buffer`` raises on the first bad byte, then advances one byte per call); it still loses
the frame behind a false start marker, which :class:`Framer` does not.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.measurements import (
    AirspeedSample,
    BaroSample,
    GpsSample,
    GroundTruth,
    ImuSample,
    MagSample,
    SensorFrame,
)
from hitl_bridge.experiments.loopback import build_plant
from hitl_bridge.mavlink import battery_link, hil
from hitl_bridge.mavlink.mav import Framer, MavEndpoint
from hitl_bridge.mavlink.transport import memory_pair


def _us_per_call(fn: Callable[[], object], n: int = 20000) -> float:
    """Best of 5 runs of n calls, microseconds per call (the minimum rejects scheduler noise)."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def machine_reference_us() -> float:
    """The machine reference alone: pymavlink packing one HIL_SENSOR (the message of
    ``codec_pack_hil_sensor_pymavlink_us``), microseconds per call."""
    frame, _, _ = _samples()
    msg = hil.HilSensorEncoder(0).encode(frame)
    mav = mavlink2.MAVLink(None, 1, 1)
    return _us_per_call(lambda: msg.pack(mav))


def _samples() -> tuple[SensorFrame, GpsSample, GroundTruth]:
    t = 4000
    frame = SensorFrame(
        time_us=t, imu=ImuSample(t, np.array([0.1, -0.2, -9.8]), np.array([0.01, 0.02, -0.03])),
        mag=MagSample(t, np.array([0.2, 0.01, 0.4])),
        baro=BaroSample(t, 1013.0, 15.0, 0.3), airspeed=AirspeedSample(t, 0.2),
    )
    gps = GpsSample(t, 47.39, 8.54, 488.0, np.array([1.0, 2.0, 0.1]), 0.8, 1.2, 3, 12)
    truth = GroundTruth(
        time_us=t, pos_ned_m=np.zeros(3), vel_ned_m_s=np.array([1.0, 2.0, 0.1]),
        q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_frd_rad_s=np.array([0.01, 0.02, 0.03]),
        accel_frd_m_s2=np.array([0.0, 0.0, -G0_M_S2]), lat_deg=47.39, lon_deg=8.54,
        alt_msl_m=488.0, air_vel_frd_m_s=np.array([2.0, 0.0, 0.0]), airspeed_m_s=2.0,
        indicated_airspeed_m_s=2.0, alpha_rad=0.0, beta_rad=0.0, on_ground=False,
    )
    return frame, gps, truth


def run() -> dict[str, float | int]:
    frame, gps, truth = _samples()
    a, b = memory_pair("bench", threaded=False)
    sim, ap = MavEndpoint(a, 1, 1), MavEndpoint(b, 1, 1)
    mav = mavlink2.MAVLink(None, 1, 1)
    enc = hil.HilSensorEncoder(0)
    controls = np.linspace(0.0, 1.0, 16)
    sensor_msg = enc.encode(frame)
    sensor_frame = sensor_msg.pack(mav)
    act_frame = hil.encode_hil_actuator_controls(4000, controls, True).pack(mav)
    framer = Framer()
    parser = mavlink2.MAVLink(None, 2, 1)
    parser.robust_parsing = True
    plain_parser = mavlink2.MAVLink(None, 2, 1)
    plant = build_plant(seed=1)
    snap, ptruth = plant.truth_snapshot(), plant.truth()
    buf = sim.txbuf
    dec = hil.HilSensorDecoder()
    out16 = np.empty(16)
    bat = (48.6, 3.2, 120.0, 0.8, 12)

    def step_codec() -> None:
        # one 250 Hz lockstep step: simulator packs sensors + truth (+ GPS every 50th step at
        # 5 Hz: counted in full here, an upper bound) in one write, autopilot parses them and
        # answers with actuators, simulator parses those.
        off = enc.frame_into(frame, buf, 0, 0, 1, 1)
        off2 = hil.hil_state_quaternion_frame(snap, ptruth, buf, off, 1, 1, 1)
        sim.send_built([off, off2, hil.hil_gps_frame(gps, buf, off2, 2, 1, 1)])
        for f in ap.recv_frames(0.0):
            if f.msg_id == 107:
                dec.decode(f)
            elif f.msg_id == 113:
                hil.decode_hil_gps(f)
        ap.send_built([hil.hil_actuator_controls_frame(4000, controls, True, ap.txbuf, 0, 0,
                                                       1, 1)])
        for f in sim.recv_frames(0.0):
            hil.parse_hil_actuator_controls(f.payload, out16)

    def act_roundtrip() -> None:
        end = hil.hil_actuator_controls_frame(4000, controls, True, buf, 0, 0, 1, 1)
        hil.parse_hil_actuator_controls(framer.feed(buf[:end].tobytes())[0].payload, out16)

    def pymavlink_step() -> None:
        m1 = enc.encode(frame).pack(mav)
        m2 = hil.encode_hil_state_quaternion(truth).pack(mav)
        m3 = hil.encode_hil_gps(gps).pack(mav)
        for m in parser.parse_buffer(m1 + m2 + m3) or []:
            m.get_type()
        m4 = hil.encode_hil_actuator_controls(4000, controls, True).pack(mav)
        parser.parse_buffer(m4)

    return {
        "codec_pack_hil_sensor_pymavlink_us": _us_per_call(lambda: sensor_msg.pack(mav)),
        "codec_encode_pack_hil_sensor_pymavlink_us": _us_per_call(
            lambda: enc.encode(frame).pack(mav)),
        "codec_pack_hil_sensor_us": _us_per_call(
            lambda: enc.frame_into(frame, buf, 0, 0, 1, 1)),
        "codec_pack_hil_gps_us": _us_per_call(lambda: hil.hil_gps_frame(gps, buf, 0, 0, 1, 1)),
        "codec_pack_hil_gps_pymavlink_us": _us_per_call(
            lambda: hil.encode_hil_gps(gps).pack(mav)),
        "codec_pack_hil_state_quaternion_us": _us_per_call(
            lambda: hil.hil_state_quaternion_frame(snap, ptruth, buf, 0, 0, 1, 1)),
        "codec_pack_hil_state_quaternion_pymavlink_us": _us_per_call(
            lambda: hil.encode_hil_state_quaternion(ptruth).pack(mav)),
        "codec_pack_hil_actuator_controls_us": _us_per_call(
            lambda: hil.hil_actuator_controls_frame(4000, controls, True, buf, 0, 0, 1, 1)),
        "codec_pack_hil_actuator_controls_pymavlink_us": _us_per_call(
            lambda: hil.encode_hil_actuator_controls(4000, controls, True).pack(mav)),
        "codec_pack_battery_status_us": _us_per_call(
            lambda: battery_link.battery_status_frame(*bat, buf, 0, 0, 1, 1)),
        "codec_pack_battery_status_pymavlink_us": _us_per_call(
            lambda: battery_link.encode_battery_status(*bat).pack(mav)),
        "codec_frame_only_hil_sensor_us": _us_per_call(
            lambda: sim.frame_payload(hil.HIL_SENSOR, b"\x01" * 65)),
        "codec_parse_frame_pymavlink_us": _us_per_call(
            lambda: plain_parser.parse_buffer(sensor_frame)),
        "codec_parse_frame_pymavlink_robust_us": _us_per_call(
            lambda: parser.parse_buffer(sensor_frame)),
        "codec_parse_frame_us": _us_per_call(lambda: framer.feed(sensor_frame)[0].unpack()),
        "codec_decode_hil_sensor_us": _us_per_call(
            lambda: hil.decode_hil_sensor(framer.feed(sensor_frame)[0])),
        "codec_parse_decode_hil_sensor_us": _us_per_call(
            lambda: dec.decode(framer.feed(sensor_frame)[0])),
        "codec_actuator_encode_decode_us": _us_per_call(act_roundtrip),
        "codec_actuator_encode_decode_pymavlink_us": _us_per_call(
            lambda: parser.parse_buffer(
                hil.encode_hil_actuator_controls(4000, controls, True).pack(mav))),
        "codec_parse_hil_actuator_controls_us": _us_per_call(
            lambda: hil.parse_hil_actuator_controls(framer.feed(act_frame)[0].payload, out16)),
        "codec_step_us": _us_per_call(step_codec, 5000),
        "codec_step_pymavlink_us": _us_per_call(pymavlink_step, 5000),
    }
