"""Configuration schemas of the plant: the vehicle (``kind: vehicle``) and the simulation
environment and sensors (``kind: sim``).

Units sit in the names (SI unless the name says otherwise). Ranges are checked by the loader
(:mod:`hitl_bridge.core.config`); cross-field rules live in ``validate()``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hitl_bridge.core.config import Invalid, num, register_kind

Vec3 = tuple[float, float, float]


# --------------------------------------------------------------------------- vehicle
@dataclass(frozen=True, kw_only=True)
class Inertia:
    """Body-frame (FRD) inertia. J = [[Jxx, 0, -Jxz], [0, Jyy, 0], [-Jxz, 0, Jzz]]."""

    jxx_kg_m2: float = num(gt=0)
    jyy_kg_m2: float = num(gt=0)
    jzz_kg_m2: float = num(gt=0)
    jxz_kg_m2: float = 0.0

    def matrix(self) -> np.ndarray:
        return np.array(
            [
                [self.jxx_kg_m2, 0.0, -self.jxz_kg_m2],
                [0.0, self.jyy_kg_m2, 0.0],
                [-self.jxz_kg_m2, 0.0, self.jzz_kg_m2],
            ]
        )

    def validate(self) -> None:
        if self.jxx_kg_m2 * self.jzz_kg_m2 - self.jxz_kg_m2**2 <= 0.0:
            raise Invalid("jxz_kg_m2", "an inertia matrix that is positive definite "
                          "(jxx*jzz > jxz^2)", self.jxz_kg_m2)
        # Triangle inequalities of a physical body (principal moments).
        eig = np.linalg.eigvalsh(self.matrix())
        if eig[0] + eig[1] < eig[2] * (1 - 1e-9):
            raise Invalid("jzz_kg_m2", "principal moments that satisfy the triangle inequality",
                          self.jzz_kg_m2)


@dataclass(frozen=True, kw_only=True)
class Aerodynamics:
    """Beard & McLain coefficient form (MODEL.md eqs. 6-9), per radian; rates non-dimensional."""

    wing_area_m2: float = num(gt=0)
    span_m: float = num(gt=0)
    chord_m: float = num(gt=0)
    stall_blend_m: float = num(gt=0)
    stall_alpha0_rad: float = num(gt=0, lt=1.5707963)
    #: below this airspeed the rate terms (which divide by V_a) are dropped
    rate_terms_min_airspeed_m_s: float = num(gt=0)
    C_L_0: float
    C_L_alpha: float
    C_L_q: float
    C_L_delta_e: float
    C_D_0: float = num(ge=0)
    C_D_alpha: float
    C_D_alpha2: float = num(ge=0)
    C_D_q: float
    C_D_delta_e: float
    C_m_0: float
    C_m_alpha: float
    C_m_q: float
    C_m_delta_e: float
    C_Y_0: float
    C_Y_beta: float
    C_Y_p: float
    C_Y_r: float
    C_Y_delta_a: float
    C_Y_delta_r: float
    C_ell_0: float
    C_ell_beta: float
    C_ell_p: float
    C_ell_r: float
    C_ell_delta_a: float
    C_ell_delta_r: float
    C_n_0: float
    C_n_beta: float
    C_n_p: float
    C_n_r: float
    C_n_delta_a: float
    C_n_delta_r: float


@dataclass(frozen=True, kw_only=True)
class Motor:
    """Rotor model T = c_T w^2, Q = c_M w^2, w = k_m * throttle + k_b, first-order lag."""

    c_t_n_per_rad_s2: float = num(gt=0)
    c_m_nm_per_rad_s2: float = num(ge=0)
    k_m_rad_s: float = num(gt=0)
    k_b_rad_s: float = num(ge=0)
    tau_up_s: float = num(gt=0)
    tau_down_s: float = num(gt=0)
    #: optional thrust that depends on the inflow (not in the paper, whose model is the static
    #: c_T w^2): with D > 0 the thrust follows the propeller's C_T(J) = C_T0 + C_T1 J + C_T2 J^2,
    #: J = V_in / (n D) = 2 pi V_in / (w D), scaled to the static c_T:
    #: T = c_T w^2 C_T(J) / C_T0 (V_in the air speed along the thrust axis, >= 0; T >= 0).
    #: The torque and the electrical power stay static. 0 = off (the default).
    propeller_diameter_m: float = num(0.0, ge=0)
    thrust_coefficients_j: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def validate(self) -> None:
        if self.propeller_diameter_m > 0 and not self.thrust_coefficients_j[0] > 0:
            raise Invalid("thrust_coefficients_j", "[C_T0, C_T1, C_T2] with C_T0 > 0 when "
                          "propeller_diameter_m is set (the inflow model)",
                          self.thrust_coefficients_j)


@dataclass(frozen=True, kw_only=True)
class Rotor:
    position_frd_m: Vec3
    #: spin seen from above (lift) or from behind (pusher); CCW rotors get a positive PX4 KM
    spin: Literal["ccw", "cw"]


@dataclass(frozen=True, kw_only=True)
class Propulsion:
    lift_motor: Motor
    #: PX4 quad-X order: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
    lift_rotors: tuple[Rotor, Rotor, Rotor, Rotor]
    pusher_motor: Motor
    pusher: Rotor


@dataclass(frozen=True, kw_only=True)
class Surface:
    max_deflection_deg: float = num(gt=0, le=60)
    max_rate_deg_s: float = num(gt=0)


@dataclass(frozen=True, kw_only=True)
class Surfaces:
    aileron: Surface
    ruddervator_right: Surface
    ruddervator_left: Surface


@dataclass(frozen=True, kw_only=True)
class Ground:
    """Stiff, damped contact points (landing gear), FRD positions from the centre of mass."""

    contact_points_frd_m: tuple[Vec3, ...]
    stiffness_n_per_m: float = num(gt=0)
    damping_n_s_per_m: float = num(ge=0)
    friction_coefficient: float = num(ge=0)
    #: viscous tangential damping used to hold the vehicle still below the Coulomb limit
    tangential_damping_n_s_per_m: float = num(ge=0)

    def validate(self) -> None:
        if len(self.contact_points_frd_m) < 3:
            raise Invalid("contact_points_frd_m", "at least 3 contact points",
                          len(self.contact_points_frd_m))


@dataclass(frozen=True, kw_only=True)
class Powertrain:
    motor_kv_rpm_per_v: float = num(gt=0)
    motor_resistance_ohm: float = num(ge=0)
    motor_no_load_current_a: float = num(ge=0)
    esc_efficiency: float = num(0.95, gt=0, le=1)
    #: optional (not in the paper's model, so 0 = off): the pack voltage at which the rotors'
    #: k_m was measured; with it the commanded rotor speed scales with the terminal voltage,
    #: w_cmd = (k_m delta + k_b) min(V / V_ref, 1), so a sagging or empty pack loses top speed
    speed_reference_voltage_v: float = num(0.0, ge=0)


@dataclass(frozen=True, kw_only=True)
class BatteryParams:
    cells: int = num(gt=0, le=24)
    capacity_mah: float = num(gt=0)
    internal_resistance_ohm: float = num(ge=0)
    initial_state_of_charge: float = num(1.0, ge=0, le=1)
    #: avionics, servos, radios
    base_load_a: float = num(0.5, ge=0)
    #: PX4 warns at 15 % by default (BAT_LOW_THR)
    low_threshold: float = num(0.15, ge=0, le=1)


#: What the paper's equations (MODEL.md eqs. 1-9) do not have and ``model: paper`` turns off
#: in the plant (:func:`hitl_bridge.model.layout.pack_params`); ``extended`` keeps them all.
#: Each is tested gone in tests/sim/test_vehicle_model.py.
PAPER_MODEL_OMITS: dict[str, str] = {
    "pusher_reaction_torque": "the pusher's reaction torque Q5 = c_M w5^2 about x_b (eq. 5 "
                              "has the lift rotors' moments only)",
    "motor_lag": "the first-order motor lag (eq. 3: 'neglecting transients in the motor', "
                 "w = k_m delta + k_b at once)",
    "stall_blending": "the flat-plate blending of C_L, C_D, C_m beyond stall (eq. 8 is "
                      "linear in alpha, quadratic for C_D, at every alpha)",
    "elevator_drag": "C_D_delta_e |delta_e| (eq. 8's C_D has no control term)",
    "drag_pitch_rate": "C_D_q q c/(2V_a) (not in eq. 8)",
    "side_force_yaw_rate": "C_Y_r r b/(2V_a) (not in eq. 8)",
    "propeller_inflow": "the optional C_T(J) inflow loss (eq. 2 is the static c_T w^2)",
    "battery_voltage_limit": "the optional rotor-speed limit of a sagging pack (eq. 3)",
}


@register_kind("vehicle")
@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    name: str
    #: "extended" (the default, for PX4 and ground-station flights): everything modelled;
    #: "paper": the plant of the paper's equations, without the terms of PAPER_MODEL_OMITS
    model: Literal["paper", "extended"] = "extended"
    mass_kg: float = num(gt=0)
    inertia: Inertia
    aero: Aerodynamics
    propulsion: Propulsion
    surfaces: Surfaces
    ground: Ground
    powertrain: Powertrain
    battery: BatteryParams


# --------------------------------------------------------------------------- environment
@dataclass(frozen=True, kw_only=True)
class Home:
    lat_deg: float = num(ge=-90, le=90)
    lon_deg: float = num(ge=-180, le=180)
    alt_msl_m: float = num(ge=-500, le=9000)


@dataclass(frozen=True, kw_only=True)
class MagneticField:
    """Earth field at home (e.g. from the WMM for the place and date)."""

    declination_deg: float = num(ge=-180, le=180)
    inclination_deg: float = num(ge=-90, le=90)
    strength_gauss: float = num(gt=0, le=1.0)


@dataclass(frozen=True, kw_only=True)
class Dryden:
    """MIL-F-8785C low-altitude Dryden turbulence, linear and angular components."""

    enabled: bool = False
    #: wind speed at 6 m (20 ft) that sets the low-altitude intensities
    wind_speed_at_6m_m_s: float = num(15.0 * 0.5144, ge=0)
    #: floor on the airspeed used in the filters (hover has V_a ~ 0)
    min_airspeed_m_s: float = num(5.0, gt=0)
    #: wingspan b in the angular (p, q, r) filters; the vehicle's 2.8956 m (9.5 ft)
    span_m: float = num(2.8956, gt=0)


@dataclass(frozen=True, kw_only=True)
class Gust:
    """Discrete (1 - cos) gust, in NED, ramp over ``length_m`` flown, then hold."""

    enabled: bool = False
    start_s: float = num(4.0, ge=0)
    length_m: Vec3 = (80.0, 80.0, 80.0)
    amplitude_m_s: Vec3 = (5.0, 5.0, 5.0)
    #: floor on the speed that converts distance flown into time (hover)
    min_speed_m_s: float = num(5.0, gt=0)


@dataclass(frozen=True, kw_only=True)
class DisturbanceMoment:
    """The paper's M_d(t) (Section 4.1): bias + amplitude * cos(2 pi f t) per body axis."""

    enabled: bool = False
    bias_nm: Vec3 = (0.2, 0.1, 0.2)
    amplitude_nm: Vec3 = (0.5, 1.0, 0.5)
    frequency_hz: Vec3 = (0.25, 0.2, 0.25)


@dataclass(frozen=True, kw_only=True)
class CoefficientUncertainty:
    """C_i <- C_i (1 + amplitude sin(2 pi f t)) for i in L, D, Y, l, m, n (Section 4.1)."""

    enabled: bool = False
    amplitude: float = num(0.2, ge=0, lt=1)
    frequency_hz: float = num(0.1, ge=0)


@dataclass(frozen=True, kw_only=True)
class Wind:
    steady_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    dryden: Dryden = field(default_factory=Dryden)
    gust: Gust = field(default_factory=Gust)
    disturbance_moment: DisturbanceMoment = field(default_factory=DisturbanceMoment)
    coefficient_uncertainty: CoefficientUncertainty = field(default_factory=CoefficientUncertainty)


# --------------------------------------------------------------------------- sensors
@dataclass(frozen=True, kw_only=True)
class ImuSensor:
    rate_hz: int = num(gt=0)
    noise_std: float = num(ge=0)
    bias_random_walk: float = num(ge=0)
    initial_bias_std: float = num(ge=0)
    saturation: float = num(gt=0)


@dataclass(frozen=True, kw_only=True)
class MagSensor:
    rate_hz: int = num(gt=0)
    noise_std_gauss: float = num(ge=0)
    bias_random_walk_gauss: float = num(ge=0)
    saturation_gauss: float = num(gt=0)


@dataclass(frozen=True, kw_only=True)
class BaroSensor:
    rate_hz: int = num(gt=0)
    noise_std_hpa: float = num(ge=0)
    bias_random_walk_hpa: float = num(ge=0)
    temperature_noise_std_c: float = num(ge=0)


@dataclass(frozen=True, kw_only=True)
class AirspeedSensor:
    rate_hz: int = num(gt=0)
    noise_std_hpa: float = num(ge=0)
    bias_random_walk_hpa: float = num(ge=0)


@dataclass(frozen=True, kw_only=True)
class GpsSensor:
    rate_hz: int = num(gt=0)
    delay_s: float = num(ge=0, le=2)
    horizontal_noise_std_m: float = num(ge=0)
    vertical_noise_std_m: float = num(ge=0)
    velocity_noise_std_m_s: float = num(ge=0)
    eph_m: float = num(gt=0)
    epv_m: float = num(gt=0)
    satellites_visible: int = num(ge=0, le=255)
    fix_type: int = num(3, ge=0, le=6)


@dataclass(frozen=True, kw_only=True)
class Sensors:
    #: m/s^2; accelerometer saturation +-16 g
    accelerometer: ImuSensor
    #: rad/s; gyroscope saturation +-2000 deg/s
    gyroscope: ImuSensor
    magnetometer: MagSensor
    barometer: BaroSensor
    airspeed: AirspeedSensor
    gps: GpsSensor


@register_kind("sim")
@dataclass(frozen=True, kw_only=True)
class SimParams:
    """Physics rate, home, environment and sensors."""

    physics_rate_hz: int = num(gt=0)
    home: Home
    magnetic_field: MagneticField
    wind: Wind
    sensors: Sensors
    #: ISA sea-level temperature offset (hot/cold day)
    isa_temperature_offset_k: float = num(0.0, ge=-60, le=60)

    def validate(self) -> None:
        if 1_000_000 % self.physics_rate_hz != 0:
            raise Invalid("physics_rate_hz", "a rate whose period is a whole number of "
                          "microseconds (divides 1000000)", self.physics_rate_hz)
        for name in ("accelerometer", "gyroscope", "magnetometer", "barometer", "airspeed", "gps"):
            rate = getattr(self.sensors, name).rate_hz
            if self.physics_rate_hz % rate != 0:
                raise Invalid(f"sensors.{name}.rate_hz",
                              f"a rate that divides physics_rate_hz ({self.physics_rate_hz})", rate)

    @property
    def dt_us(self) -> int:
        return 1_000_000 // self.physics_rate_hz
