"""PX4 parameter file and PARAM_SET/PARAM_VALUE exchange (hitl_bridge.bridge.px4_params).

Facts asserted: the shipped files parse, names fit MAVLink's 16-char param_id, types are
PX4's 6/9; the geometry and surface torques agree with the vehicle and the plant's sign
conventions; int32 travels byte-wise (PX4's memcpy into param_value) and round-trips exactly;
a fake PX4 on UDP loopback accepts known names, keeps its value for a read-only one and
ignores an unknown one, which is reported as not acknowledged.
"""

from __future__ import annotations

import math
import struct
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.bridge.px4_params import (
    ParamFileError,
    Px4Param,
    apply_params,
    decode_param_value,
    encode_param_value,
    format_param_file,
    param_set_frame,
    read_param_file,
)
from hitl_bridge.core import config
from hitl_bridge.core.outputs import OutputMapConfig
from hitl_bridge.core.params import VehicleParams
from hitl_bridge.mavlink.param_store import ParamType
from hitl_bridge.mavlink.transport import memory_pair

ROOT = Path(__file__).resolve().parents[2]
PARAMS = ROOT / "configs" / "px4" / "dual_system_hybrid.params"
HITL_PARAMS = ROOT / "configs" / "px4" / "dual_system_hybrid_hitl.params"
VEHICLE = ROOT / "configs" / "vehicles" / "dual_system_hybrid.yaml"
OUTPUTS = ROOT / "configs" / "outputs" / "standard_vtol.yaml"


def _by_name(path: Path) -> dict[str, int | float]:
    return {p.name: p.value for p in read_param_file(path, vehicle_id=1)}


# --------------------------------------------------------------------------- shipped files

@pytest.mark.parametrize("path", [PARAMS, HITL_PARAMS], ids=lambda p: p.name)
def test_shipped_files_parse(path: Path) -> None:
    params = read_param_file(path, vehicle_id=1)
    assert params
    for p in params:
        assert len(p.name) <= 16
        assert p.type in (6, 9)
        # PX4 ints are int32 and must not be written as floats (QGC sends the type as given)
        assert isinstance(p.value, int) == (p.type is ParamType.INT32)


def test_geometry_matches_vehicle_config() -> None:
    v = config.load(VEHICLE, VehicleParams)
    p = _by_name(PARAMS)
    assert p["CA_ROTOR_COUNT"] == 5
    prop = v.propulsion
    ratio = prop.lift_motor.c_m_nm_per_rad_s2 / prop.lift_motor.c_t_n_per_rad_s2
    for i, rotor in enumerate(prop.lift_rotors):
        # float32 storage and 3 decimals (module.yaml) -> compare to 1e-3 m
        assert_allclose([p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_PZ"]],
                        rotor.position_frd_m, atol=1e-6)
        sign = 1.0 if rotor.spin == "ccw" else -1.0  # PX4: KM > 0 for CCW
        assert_allclose(p[f"CA_ROTOR{i}_KM"], sign * ratio, atol=1e-3)
    assert_allclose([p["CA_ROTOR4_PX"], p["CA_ROTOR4_PY"], p["CA_ROTOR4_PZ"]],
                    prop.pusher.position_frd_m, atol=1e-6)
    assert_allclose([p["CA_ROTOR4_AX"], p["CA_ROTOR4_AY"], p["CA_ROTOR4_AZ"]], [1, 0, 0])
    # pusher CW seen from behind -> body reaction torque along -x; PX4's is -CT*KM*axis
    assert prop.pusher.spin == "cw" and p["CA_ROTOR4_KM"] > 0


def test_hover_thrust_is_weight_over_full_thrust() -> None:
    v = config.load(VEHICLE, VehicleParams)
    lm = v.propulsion.lift_motor
    t_max_n = lm.c_t_n_per_rad_s2 * lm.k_m_rad_s**2  # 84.5 N per rotor at full command
    frac = v.mass_kg * 9.80665 / (4.0 * t_max_n)
    p = _by_name(PARAMS)
    assert p["THR_MDL_FAC"] == 1.0  # thrust ~ u^2 in the plant: PX4 must take sqrt
    # MPC_THR_HOVER is a starting point for PX4's hover-thrust estimator: 0.01 is plenty
    assert_allclose(p["MPC_THR_HOVER"], frac, atol=0.01)


def test_airspeeds_ordered_and_above_stall() -> None:
    v = config.load(VEHICLE, VehicleParams)
    p = _by_name(PARAMS)
    assert p["FW_AIRSPD_STALL"] < p["FW_AIRSPD_MIN"] <= p["VT_ARSP_TRANS"] \
        < p["FW_AIRSPD_TRIM"] < p["FW_AIRSPD_MAX"]
    assert p["VT_ARSP_BLEND"] < p["VT_ARSP_TRANS"]
    # level flight at FW_AIRSPD_MIN needs a lift coefficient below the plant's linear range
    a = v.aero
    cl_needed = 2 * v.mass_kg * 9.80665 / (1.225 * a.wing_area_m2 * p["FW_AIRSPD_MIN"] ** 2)
    assert cl_needed < a.C_L_0 + a.C_L_alpha * a.stall_alpha0_rad
    assert p["WEIGHT_BASE"] == p["WEIGHT_GROSS"] == v.mass_kg


def _level_trim(v: VehicleParams, airspeed_m_s: float) -> tuple[float, float]:
    """(alpha, delta_e) rad of wings-level unaccelerated flight at ``airspeed_m_s`` (sea level):
    lift = weight and zero pitching moment, from the plant's linear coefficients (thrust and
    drag moments left out; delta_e positive trailing edge down)."""
    a = v.aero
    cl = 2 * v.mass_kg * 9.80665 / (1.225 * a.wing_area_m2 * airspeed_m_s ** 2)
    alpha, delta_e = np.linalg.solve([[a.C_L_alpha, a.C_L_delta_e], [a.C_m_alpha, a.C_m_delta_e]],
                                     [cl - a.C_L_0, -a.C_m_0])
    return float(alpha), float(delta_e)


def test_fixed_wing_trim_matches_plant() -> None:
    """FW_PSP_OFF is the level-flight pitch (= alpha) and TRIM_PITCH the elevator PX4 needs
    at FW_AIRSPD_TRIM; TRIM_PITCH + FW_DTRIM_P_VMAX the elevator at FW_AIRSPD_MAX. PX4's pitch
    torque +1 is full trailing edge up (the output map reverses the ruddervators)."""
    v = config.load(VEHICLE, VehicleParams)
    p = _by_name(PARAMS)
    full_rad = math.radians(v.surfaces.ruddervator_right.max_deflection_deg)
    alpha_trim, de_trim = _level_trim(v, p["FW_AIRSPD_TRIM"])
    alpha_tr, _ = _level_trim(v, p["VT_ARSP_TRANS"])
    # the transition ramps the pitch to FW_PSP_OFF: between the alphas at VT_ARSP_TRANS and trim
    assert alpha_trim - 0.01 <= math.radians(p["FW_PSP_OFF"]) <= alpha_tr + 0.01
    assert_allclose(p["TRIM_PITCH"], -de_trim / full_rad, atol=0.02)
    _, de_max = _level_trim(v, p["FW_AIRSPD_MAX"])
    assert_allclose(p["TRIM_PITCH"] + p["FW_DTRIM_P_VMAX"], -de_max / full_rad, atol=0.03)


def test_output_functions_follow_channel_map() -> None:
    p = _by_name(PARAMS)
    h = _by_name(HITL_PARAMS)
    out = config.load(OUTPUTS, OutputMapConfig)
    order = {ch.control: ch.actuator for ch in out.channels}
    expect = {"lift_1": 101, "lift_2": 102, "lift_3": 103, "lift_4": 104, "pusher": 105,
              "aileron": 201, "ruddervator_right": 202, "ruddervator_left": 203}
    for control, actuator in order.items():
        assert p[f"PWM_MAIN_FUNC{control + 1}"] == expect[actuator]
        assert h[f"HIL_ACT_FUNC{control + 1}"] == expect[actuator]
    assert h["SYS_HITL"] == 1
    assert [p["CA_SV_CS0_TYPE"], p["CA_SV_CS1_TYPE"], p["CA_SV_CS2_TYPE"]] == [15, 14, 13]


def test_surface_torque_signs_match_plant() -> None:
    """+1 on each PX4 servo, through the output map and the plant's aero coefficients, must
    produce torques with the signs PX4's CA_SV_CSn_TRQ_* promise (roll, pitch, yaw)."""
    from hitl_bridge.core.outputs import ChannelMap

    v = config.load(VEHICLE, VehicleParams)
    cmap = ChannelMap(config.load(OUTPUTS, OutputMapConfig), v)
    p = _by_name(PARAMS)
    a = v.aero
    servo_of = {"aileron": 0, "ruddervator_right": 1, "ruddervator_left": 2}
    for ch in config.load(OUTPUTS, OutputMapConfig).channels:
        if ch.actuator not in servo_of:
            continue
        cs = servo_of[ch.actuator]
        d = float(cmap.gain[ch.control])  # rad per unit PX4 command (sign = direction)
        if ch.actuator == "aileron":
            torque = np.array([a.C_ell_delta_a * d, 0.0, a.C_n_delta_a * d])
        else:
            right = ch.actuator == "ruddervator_right"
            de, dr = 0.5 * d, (0.5 * d if right else -0.5 * d)  # model.aerodynamics.atail_mix
            torque = np.array([a.C_ell_delta_r * dr, a.C_m_delta_e * de, a.C_n_delta_r * dr])
        trq = np.array([p[f"CA_SV_CS{cs}_TRQ_R"], p[f"CA_SV_CS{cs}_TRQ_P"],
                        p[f"CA_SV_CS{cs}_TRQ_Y"]])
        for k in range(3):
            if trq[k] != 0.0:
                assert np.sign(torque[k]) == np.sign(trq[k]), (ch.actuator, k, torque, trq)


# --------------------------------------------------------------------------- file errors

@pytest.mark.parametrize("line, expect", [
    ("1 1 MPC_THR_HOVER 0.3 9", "expected 5 tab-separated fields"),
    ("1\t1\tMPC_THR_HOVER\t0.3", "expected 5 tab-separated fields"),
    ("1\t1\tTHIS_NAME_IS_TOO_LONG\t1\t6", "expected a parameter name of 1..16"),
    ("1\t1\tVT_TYPE\t2\t7", "expected type 6 (INT32) or 9 (REAL32)"),
    ("1\t1\tVT_TYPE\t2.5\t6", "expected an int32 value for VT_TYPE"),
    ("1\t1\tVT_TYPE\t4294967296\t6", "expected an int32 value"),
    ("1\t1\tFW_AIRSPD_MIN\tnan\t9", "expected a finite float value"),
    ("1\t1\tFW_AIRSPD_MIN\tfast\t9", "expected a finite float value"),
    ("x\t1\tVT_TYPE\t2\t6", "expected vehicle_id an integer"),
    ("2\t1\tVT_TYPE\t2\t6", "expected vehicle_id 1, got 2"),
])
def test_malformed_line_gives_one_line_error(tmp_path: Path, line: str, expect: str) -> None:
    f = tmp_path / "bad.params"
    f.write_text("# header\n\n1\t1\tMC_AIRMODE\t1\t6\n" + line + "\n")
    with pytest.raises(ParamFileError) as exc:
        read_param_file(f, vehicle_id=1)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}:4: ")
    assert expect in msg


def test_duplicate_name_is_an_error(tmp_path: Path) -> None:
    f = tmp_path / "dup.params"
    f.write_text("1\t1\tVT_TYPE\t2\t6\n1\t1\tVT_TYPE\t2\t6\n")
    with pytest.raises(ParamFileError, match=r"dup.params:2: .*already on line 1"):
        read_param_file(f)


def test_format_then_read_round_trips(tmp_path: Path) -> None:
    params = read_param_file(PARAMS)
    f = tmp_path / "rt.params"
    f.write_text(format_param_file(params, header=["round trip"]))
    assert read_param_file(f) == params


# --------------------------------------------------------------------------- encoding

@given(st.integers(min_value=-(2**31), max_value=2**31 - 1))
def test_int32_bytewise_round_trip(value: int) -> None:
    raw = encode_param_value(value, ParamType.INT32)
    assert raw == struct.pack("<i", value)  # memcpy of the int32, not float(value)
    assert decode_param_value(raw, ParamType.INT32) == value
    # through a real PARAM_SET frame: the 4 payload bytes are exactly the int32's bytes
    mav = mavlink2.MAVLink(None, 255, 190)
    frame = param_set_frame(mav, Px4Param("SYS_AUTOSTART", value, ParamType.INT32), 1, 1)
    msg = mavlink2.MAVLink(None).decode(bytearray(frame))  # CRC-valid, pymavlink accepts it
    assert msg.get_type() == "PARAM_SET" and msg.param_id == "SYS_AUTOSTART"
    payload = frame[10:10 + frame[1]].ljust(23, b"\x00")  # MAVLink 2 trims trailing zeros
    assert payload[:4] == raw


def test_int32_is_not_cast_to_float() -> None:
    raw = encode_param_value(101, ParamType.INT32)
    as_float = struct.unpack("<f", raw)[0]
    assert as_float != 101.0 and 0.0 < as_float < 1e-40  # a denormal, the C-cast form differs
    # a signalling-NaN bit pattern survives (a Python float round trip would quieten it)
    v = -4194305  # 0xFFBFFFFF
    assert decode_param_value(encode_param_value(v, ParamType.INT32), ParamType.INT32) == v


def test_real32_encoding_is_ieee_binary32() -> None:
    raw = encode_param_value(0.1, ParamType.REAL32)
    assert raw == struct.pack("<f", 0.1)
    # binary32 spacing near 0.1 is 7.5e-9: the decoded value differs from 0.1 by less
    assert_allclose(decode_param_value(raw, ParamType.REAL32), 0.1, rtol=1e-7)
    with pytest.raises(ValueError):
        encode_param_value(math.inf, ParamType.REAL32)


# --------------------------------------------------------------------------- fake PX4

class FakePx4:
    """A tiny PX4 parameter server in a thread, on one end of an in-memory link (``link`` is
    the other: the parameter protocol is tested, not a socket): PARAM_SET on a known name
    stores the raw 4 bytes (PX4's param_set(param, &set.param_value)) and echoes PARAM_VALUE;
    an unknown name gets only a STATUSTEXT, as PX4's mavlink_parameters.cpp; ``read_only``
    names echo their old value (a firmware that refuses the change)."""

    def __init__(self, params: dict[str, tuple[bytes, int]], read_only: set[str]) -> None:
        self.params = dict(params)
        self.read_only = read_only
        self.sets_received: list[str] = []
        self.link, self._end = memory_pair("fake-px4")
        self.mav = mavlink2.MAVLink(None, 1, 1)
        self.mav.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakePx4:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._end.close()
        self.link.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            data = self._end.recv(0.05)
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "PARAM_SET" or msg.target_system != 1:
                    continue
                frame = bytes(msg.get_msgbuf())
                raw = frame[10:10 + min(frame[1], 4)].ljust(4, b"\x00")
                name = msg.param_id
                self.sets_received.append(name)
                if name not in self.params:
                    txt = mavlink2.MAVLink_statustext_message(6, f"[pm] unknown param: {name}"
                                                              .encode())
                    self._end.send(txt.pack(self.mav))
                    continue
                old_raw, ptype = self.params[name]
                if name not in self.read_only:
                    self.params[name] = (raw, ptype)
                stored = self.params[name][0]
                self._end.send(self._param_value(name, stored, ptype))

    def _param_value(self, name: str, raw: bytes, ptype: int) -> bytes:
        idx = sorted(self.params).index(name)
        payload = struct.pack("<4sHH16sB", raw, len(self.params), idx,
                              name.encode().ljust(16, b"\x00"), ptype)
        msg = mavlink2.MAVLink_param_value_message(name.encode(), 0.0, ptype,
                                                   len(self.params), idx)
        frame: bytes = msg._pack(self.mav, msg.crc_extra, payload)
        return frame


def test_apply_params_against_fake_px4() -> None:
    i32 = int(ParamType.INT32)
    f32 = int(ParamType.REAL32)
    known = {"VT_TYPE": (struct.pack("<i", 0), i32),
             "MPC_THR_HOVER": (struct.pack("<f", 0.5), f32),
             "SYS_AUTOSTART": (struct.pack("<i", 1040), i32),
             "CA_SV_CS1_TYPE": (struct.pack("<i", 1), i32)}
    want = [Px4Param("VT_TYPE", 2, ParamType.INT32),
            Px4Param("MPC_THR_HOVER", 0.32, ParamType.REAL32),
            Px4Param("NOT_A_PX4_PARAM", 1, ParamType.INT32),
            Px4Param("CA_SV_CS1_TYPE", 14, ParamType.INT32),
            Px4Param("SYS_AUTOSTART", 4001, ParamType.INT32)]
    with FakePx4(known, read_only={"SYS_AUTOSTART"}) as px4:
        result = apply_params(px4.link, want, timeout_s=0.2, retries=1)
        stored = dict(px4.params)
        sets = list(px4.sets_received)
    assert result.accepted == ["VT_TYPE", "MPC_THR_HOVER", "CA_SV_CS1_TYPE"]
    assert result.not_acknowledged == ["NOT_A_PX4_PARAM"]
    assert result.refused == {"SYS_AUTOSTART": 1040}
    assert not result.ok
    # the fake stored the bytes PX4 would: int32 memcpy, float32 IEEE
    assert stored["VT_TYPE"][0] == struct.pack("<i", 2)
    assert stored["CA_SV_CS1_TYPE"][0] == struct.pack("<i", 14)
    assert stored["MPC_THR_HOVER"][0] == struct.pack("<f", 0.32)
    # bounded retries: the unknown name was sent 1 + retries times, the known ones once
    assert sets.count("NOT_A_PX4_PARAM") == 2
    assert sets.count("VT_TYPE") == 1
    assert "no echo (unknown?): NOT_A_PX4_PARAM" in result.summary()


def test_apply_params_without_peer_returns_all_unacknowledged() -> None:
    # a peer that never answers: the call must return, not hang
    ours, silent = memory_pair("silent-px4")
    try:
        params = read_param_file(PARAMS)[:2]
        result = apply_params(ours, params, timeout_s=0.05, retries=1)
    finally:
        ours.close()
        silent.close()
    assert result.not_acknowledged == [p.name for p in params]
    assert all(o.attempts == 2 for o in result.outcomes)


def test_apply_params_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="timeout_s"):
        apply_params("memory://x", [], timeout_s=0.0)
    with pytest.raises(ValueError, match="retries"):
        apply_params("memory://x", [], timeout_s=0.1, retries=-1)


def test_cli_px4_params(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from hitl_bridge.cli import main

    assert main(["px4-params", str(PARAMS), str(HITL_PARAMS)]) == 0
    assert "ok:" in capsys.readouterr().out
    bad = tmp_path / "bad.params"
    bad.write_text("1\t1\tVT_TYPE\t2\t7\n")
    assert main(["px4-params", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{bad}:1: expected type 6" in err
