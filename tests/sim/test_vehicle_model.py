"""``model: paper | extended``: every term the paper's equations lack is gone from the plant
with ``paper`` and present with ``extended`` (one check per entry of PAPER_MODEL_OMITS)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Literal

import numpy as np
import pytest
from numpy.testing import assert_allclose
from plant_fixtures import sim, vehicle

from hitl_bridge.core.params import PAPER_MODEL_OMITS, VehicleParams
from hitl_bridge.model.aerodynamics import aero_forces
from hitl_bridge.model.layout import (
    N_OUT,
    N_ROTORS,
    N_WIND,
    P_CDQ,
    P_CYR,
    P_ROTOR,
    R_KV1,
    R_KV2,
    R_STRIDE,
    W_SCALE,
    pack_params,
)
from hitl_bridge.sim.plant import NoSensors, Plant, StillAir
from hitl_bridge.sim.propulsion import motor_update, propulsion_forces

Model = Literal["paper", "extended"]
DT = 0.004
RHO = 1.225


def _v(model: Model) -> VehicleParams:
    return dataclasses.replace(vehicle(), model=model)


def _p(model: Model, v: VehicleParams | None = None) -> np.ndarray:
    return pack_params(dataclasses.replace(v or vehicle(), model=model), sim(), DT)


def _aero(p: np.ndarray, alpha_rad: float, delta_e_rad: float = 0.0, q: float = 0.0,
          r: float = 0.0, va: float = 20.0) -> tuple[float, float, np.ndarray]:
    """(lift, drag, force FRD) N at angle of attack ``alpha_rad``, beta 0, level body."""
    vel = np.array([va * math.cos(alpha_rad), 0.0, va * math.sin(alpha_rad)])
    wind = np.zeros(N_WIND)
    wind[W_SCALE] = 1.0
    f, m, out = np.zeros(3), np.zeros(3), np.zeros(N_OUT)
    aero_forces(vel, np.array([0.0, q, r]), np.eye(3), np.array([0.0, delta_e_rad, delta_e_rad]),
                wind, RHO, p, f, m, out)
    sa, ca = math.sin(alpha_rad), math.cos(alpha_rad)
    return f[0] * sa - f[2] * ca, -f[0] * ca - f[2] * sa, f


def _q_bar_s(va: float = 20.0) -> float:
    return 0.5 * RHO * va * va * vehicle().aero.wing_area_m2


def check_pusher_reaction_torque(model: Model) -> bool:
    """The pusher alone at 500 rad/s: a rolling moment c_M w^2 (extended) or none (paper)."""
    w = np.zeros(N_ROTORS)
    w[4] = 500.0
    f, m, t = np.zeros(3), np.zeros(3), np.zeros(N_ROTORS)
    propulsion_forces(w, _p(model), f, m, t, np.zeros(3))
    c_m = vehicle().propulsion.pusher_motor.c_m_nm_per_rad_s2
    assert_allclose(t[4], vehicle().propulsion.pusher_motor.c_t_n_per_rad_s2 * 500.0**2)
    assert_allclose(m[1:], 0.0, atol=1e-12)
    if model == "paper":
        assert_allclose(m[0], 0.0, atol=1e-12)
        return False
    assert_allclose(abs(m[0]), c_m * 500.0**2, rtol=1e-12)  # 1.42 N m
    return True


def check_motor_lag(model: Model) -> bool:
    """One physics step from rest at throttle 0.5: at k_m/2 at once (paper) or lagging."""
    x = np.zeros(21)
    motor_update(x, np.full(5, 0.5), _p(model))
    target = 0.5 * vehicle().propulsion.lift_motor.k_m_rad_s
    if model == "paper":
        assert_allclose(x[13:18], target, rtol=1e-15)
        return False
    tau = vehicle().propulsion.lift_motor.tau_up_s
    assert_allclose(x[13:18], target * -math.expm1(-DT / tau), rtol=1e-12)
    return True


def check_stall_blending(model: Model) -> bool:
    """At alpha = 40 deg the lift is the linear C_L0 + C_La alpha (paper) or well below it."""
    a = vehicle().aero
    alpha = math.radians(40.0)
    lift, _, _ = _aero(_p(model), alpha)
    linear = _q_bar_s() * (a.C_L_0 + a.C_L_alpha * alpha)
    if model == "paper":
        assert_allclose(lift, linear, rtol=1e-9)
        return False
    assert lift < 0.5 * linear
    return True


def check_elevator_drag(model: Model) -> bool:
    """10 deg of elevator at alpha 0 adds C_D_de |de| of drag (extended) or nothing."""
    p = _p(model)
    _, d0, _ = _aero(p, 0.0)
    _, d1, _ = _aero(p, 0.0, math.radians(10.0))
    extra = _q_bar_s() * vehicle().aero.C_D_delta_e * math.radians(10.0)
    if model == "paper":
        assert_allclose(d1, d0, rtol=1e-12)
        return False
    assert_allclose(d1 - d0, extra, rtol=1e-9)
    return True


def _with_aero(**kw: float) -> VehicleParams:
    v = vehicle()
    return dataclasses.replace(v, aero=dataclasses.replace(v.aero, **kw))


def check_drag_pitch_rate(model: Model) -> bool:
    """A vehicle file with C_D_q = 0.5 (the shipped one has 0): packed as 0 by paper."""
    p = _p(model, _with_aero(C_D_q=0.5))
    return bool(p[P_CDQ] != 0.0)


def check_side_force_yaw_rate(model: Model) -> bool:
    """A vehicle file with C_Y_r = 0.3 (the shipped one has 0): packed as 0 by paper."""
    p = _p(model, _with_aero(C_Y_r=0.3))
    return bool(p[P_CYR] != 0.0)


def check_propeller_inflow(model: Model) -> bool:
    """vtolsim's C_T(J) on every motor: its inflow terms packed (extended) or zero (paper)."""
    v = vehicle()
    motor = dataclasses.replace(v.propulsion.lift_motor, propeller_diameter_m=0.508,
                                thrust_coefficients_j=(0.09357, -0.06044, -0.1079))
    prop = dataclasses.replace(v.propulsion, lift_motor=motor, pusher_motor=motor)
    p = _p(model, dataclasses.replace(v, propulsion=prop))
    kv = [p[P_ROTOR + i * R_STRIDE + k] for i in range(N_ROTORS) for k in (R_KV1, R_KV2)]
    return any(k != 0.0 for k in kv)


def check_battery_voltage_limit(model: Model) -> bool:
    """A pack reference voltage in the file: used (extended) or ignored (paper)."""
    v = _v(model)
    v = dataclasses.replace(v, powertrain=dataclasses.replace(v.powertrain,
                                                              speed_reference_voltage_v=50.4))
    pl = Plant(v, sim(), np.random.default_rng(0), wind_model=StillAir(),
               sensor_suite=NoSensors())
    return bool(pl._speed_reference_v > 0.0)


CHECKS: dict[str, Callable[[Model], bool]] = {
    "pusher_reaction_torque": check_pusher_reaction_torque,
    "motor_lag": check_motor_lag,
    "stall_blending": check_stall_blending,
    "elevator_drag": check_elevator_drag,
    "drag_pitch_rate": check_drag_pitch_rate,
    "side_force_yaw_rate": check_side_force_yaw_rate,
    "propeller_inflow": check_propeller_inflow,
    "battery_voltage_limit": check_battery_voltage_limit,
}


def test_every_omitted_term_has_a_check() -> None:
    assert set(CHECKS) == set(PAPER_MODEL_OMITS)


@pytest.mark.parametrize("term", sorted(PAPER_MODEL_OMITS))
def test_term_present_in_extended_and_gone_in_paper(term: str) -> None:
    assert CHECKS[term]("extended") is True
    assert CHECKS[term]("paper") is False


def test_extended_is_the_default_and_paper_keeps_everything_else() -> None:
    assert vehicle().model == "extended"
    pe, pp = _p("extended"), _p("paper")
    differ = np.flatnonzero(pe != pp)
    # only the stall alpha0, C_D_delta_e, the lag factors (2 per rotor) and the pusher's
    # reaction axis (one nonzero entry)
    assert len(differ) == 1 + 1 + 2 * N_ROTORS + 1
    # the same lift in the linear range, where the blending is ~0 either way
    lift_e, _, _ = _aero(pe, math.radians(3.0))
    lift_p, _, _ = _aero(pp, math.radians(3.0))
    assert_allclose(lift_p, lift_e, rtol=1e-6)
