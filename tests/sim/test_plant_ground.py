"""Ground contact: resting compression, no sinking, no bounce, friction holds the vehicle."""

import numpy as np
from numpy.testing import assert_allclose
from plant_fixtures import plant

from hitl_bridge.core.constants import G0_M_S2 as G_M_S2
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.model.layout import P_AERO_ON, X_POS, X_VEL


def _static(pl: object) -> float:
    v = pl.vehicle  # type: ignore[attr-defined]
    return float(v.mass_kg * G_M_S2 / (len(v.ground.contact_points_frd_m)
                                       * v.ground.stiffness_n_per_m))


def test_rests_without_sinking_at_static_compression() -> None:
    pl = plant()
    pl.reset(pos_ned_m=[0.0, 0.0, -0.26])  # 1 cm above the ground
    u = ActuatorInputs.zeros()
    pens = []
    for _ in range(2500):  # 10 s
        pl.step(u)
        pens.append(pl.ground_penetration_m)
    # the steady compression is m g / (4 k) = 5 mm; 1 mm is the tolerance asked for, the
    # model reaches it to 1e-9 m once the critically damped mode has decayed (~0.2 s)
    assert_allclose(pens[-1], _static(pl), atol=1e-3)
    assert_allclose(np.array(pens[-1250:]), _static(pl), atol=1e-6)  # no creep in the last 5 s
    assert_allclose(pl.x[X_VEL:X_VEL + 3], 0.0, atol=1e-9)


def test_drop_from_1m_does_not_bounce() -> None:
    pl = plant()
    pl.p[P_AERO_ON] = 0.0
    pl.reset(pos_ned_m=[0.0, 0.0, -1.25])  # gear 1 m above the ground
    u = ActuatorInputs.zeros()
    touched = False
    max_height_after = -np.inf
    for _ in range(750):
        pl.step(u)
        if pl.on_ground:
            touched = True
        elif touched:
            max_height_after = max(max_height_after, -pl.ground_penetration_m)
    assert touched
    # critically damped gear: no lift-off after touch-down (allow 3 mm of numerical rebound)
    assert max_height_after < 3e-3
    assert_allclose(pl.ground_penetration_m, _static(pl), atol=1e-3)


def test_takes_off_and_friction_stops_sliding() -> None:
    pl = plant()
    pl.reset(on_ground=True, vel_b_m_s=[2.0, 0.0, 0.0])
    u = ActuatorInputs.zeros()
    for _ in range(500):
        pl.step(u)
    # Coulomb-limited viscous friction stops a 2 m/s slide within 2 s (mu g = 4.9 m/s^2)
    assert abs(pl.x[X_VEL]) < 1e-3
    assert pl.x[X_POS] < 2.0 * 2.0 / (2 * 0.5 * G_M_S2) * 1.5  # not farther than ~1.5 x v^2/2mu g
    # full throttle on the lift rotors lifts it off
    up = ActuatorInputs(np.array([1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    for _ in range(250):
        pl.step(up)
    assert not pl.on_ground and pl.x[X_POS + 2] < -1.0
