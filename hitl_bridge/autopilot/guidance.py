"""Outer loops and the flight-mode logic of a dual-system hybrid UAV (paper Section 4.2).

The guidance turns a navigation command (where to go, in which configuration) and the state
estimate into the attitude reference Θ_d and the two thrust commands the allocator needs:
T_RW (sum of the lift rotors, along -z_b) and T_FW (the pusher, Remark 4).

Modes (the VTOL states PX4 reports in EXTENDED_SYS_STATE):

* ``MC`` (rotary wing): position -> velocity -> acceleration -> (φ_d, θ_d, T_RW), yaw held.
* ``TRANSITION_FW`` (forward): pusher at full thrust, attitude reference zero (paper), altitude
  held by the lift rotors; complete at V_a >= 18 m/s.
* ``FW`` (fixed wing): airspeed -> T_FW, altitude -> pitch, course -> roll (or a roll program),
  yaw reference from the coordinated turn ψ̇_d = g tan φ_d / V_a.
* ``TRANSITION_MC`` (backward): pusher off, pitch reference from an airspeed PID limited to 2°
  (paper), altitude held by the lift rotors; complete at V_a < 8 m/s.

Choice (not in the paper): when FW begins, the lift rotors are not cut at once but faded out over
``fw_blend_s`` (PX4's standard VTOL does the same after its transition airspeed), because at
18 m/s with θ = 0 the wing carries only a quarter of the weight; cutting the rotors before the
pitch loop has raised α would cost several metres of altitude.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.allocation import AllocationMode
from hitl_bridge.core.config import num
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.rotations import wrap_pi

F64 = NDArray[np.float64]


class VtolState(enum.IntEnum):
    """Values of MAV_VTOL_STATE (mavlink common.xml)."""

    TRANSITION_FW = 1  # MAV_VTOL_STATE_TRANSITION_TO_FW
    TRANSITION_MC = 2  # MAV_VTOL_STATE_TRANSITION_TO_MC
    MC = 3
    FW = 4


@dataclass(frozen=True, kw_only=True)
class GuidanceParams:
    # --- rotary wing
    pos_p_1_s: float = num(0.8, gt=0)
    vel_p_1_s: float = num(1.8, gt=0)
    vel_i_1_s2: float = num(0.4, ge=0)
    max_horizontal_speed_m_s: float = num(8.0, gt=0)
    max_climb_rate_m_s: float = num(4.0, gt=0)
    max_descent_rate_m_s: float = num(2.5, gt=0)
    landing_descent_rate_m_s: float = num(0.7, gt=0)
    #: below this height the descent slows to landing_descent_rate_m_s
    landing_slow_height_m: float = num(6.0, gt=0)
    alt_p_1_s: float = num(1.0, gt=0)
    vz_p_1_s: float = num(3.0, gt=0)
    vz_i_1_s2: float = num(1.5, ge=0)
    max_tilt_deg: float = num(25.0, gt=0, lt=60)
    #: horizontal acceleration the position loop may ask (braking from the back transition's
    #: 8 m/s with the full 25 deg tilt overshot to 33 deg)
    max_horizontal_accel_m_s2: float = num(1.5, gt=0)
    max_accel_m_s2: float = num(4.0, gt=0)
    # --- transitions
    transition_fw_airspeed_m_s: float = num(18.0, gt=0)
    transition_mc_airspeed_m_s: float = num(8.0, gt=0)
    transition_pusher_thrust_n: float = num(80.0, gt=0)
    back_transition_pitch_max_deg: float = num(2.0, ge=0)
    back_transition_speed_p: float = num(0.02, ge=0)  # rad per m/s
    back_transition_speed_i: float = num(0.005, ge=0)
    back_transition_speed_d: float = num(0.0, ge=0)
    fw_blend_s: float = num(1.5, ge=0)
    # --- fixed wing
    cruise_airspeed_m_s: float = num(21.0, gt=0)
    airspeed_p_n_per_m_s: float = num(8.0, ge=0)
    airspeed_i_n_per_m: float = num(3.0, ge=0)
    max_pusher_thrust_n: float = num(84.0, gt=0)
    #: pusher feed-forward D = k V^2: level-flight drag of the vehicle near cruise (~7.6 N at
    #: 21 m/s from the vehicle's polar at the trim alpha)
    drag_feedforward_n_s2_per_m2: float = num(0.0173, ge=0)
    alt_to_pitch_p_rad_per_m: float = num(0.04, ge=0)
    alt_to_pitch_i_rad_per_m_s: float = num(0.01, ge=0)
    climb_to_pitch_d_rad_per_m_s: float = num(0.06, ge=0)
    fw_pitch_trim_deg: float = num(5.75, ge=-10, le=15)  # cruise trim at 21 m/s
    fw_pitch_max_deg: float = num(15.0, gt=0)
    course_to_roll_p: float = num(1.2, ge=0)
    fw_roll_max_deg: float = num(30.0, gt=0, lt=60)
    #: minimum airspeed in the coordinated-turn yaw rate (avoid dividing by ~0)
    turn_min_airspeed_m_s: float = num(10.0, gt=0)
    #: first-order low-pass on the roll/pitch references the outer loops compute (not on an
    #: attitude program). The loops see velocity quantized to 1 cm/s over MAVLink and sensor
    #: noise; unfiltered, each tick's jitter reached the reference TD, whose fhan acceleration
    #: (fed forward as Θ̈_d) is bang-bang for tiny errors: ruddervators chattered +-4 deg.
    attitude_ref_tau_s: float = num(0.1, ge=0)


@dataclass(slots=True)
class NavCommand:
    """What the commander (mission sequencer or ground station) wants.

    ``pos_ned_m``: target position relative to home (MC: hold/fly-to; FW: the point to fly
    towards, its down component gives the altitude). ``yaw_rad``: MC heading (None: hold).
    ``vtol``: the configuration wanted; the guidance runs the transition when it differs.
    ``roll_program_rad``: FW roll reference overriding course guidance (the paper's sinusoid).
    ``land``: MC descend to the ground at pos_ned_m's horizontal position.
    """

    pos_ned_m: F64 = field(default_factory=lambda: np.zeros(3))
    yaw_rad: float | None = None
    vtol: VtolState = VtolState.MC
    airspeed_m_s: float | None = None
    roll_program_rad: float | None = None
    land: bool = False
    #: fly at this horizontal velocity instead of to a position (MC), NED m/s
    vel_ned_m_s: F64 | None = None
    #: attitude reference program [φ_d, θ_d, ψ_d] (rad) replacing the position/course loops
    #: (the paper's step tests); altitude (MC) and airspeed (FW) are still held, and in FW the
    #: yaw reference still comes from the coordinated turn, as in the paper
    attitude_rad: F64 | None = None


@dataclass(slots=True)
class Setpoint:
    theta_d_rad: F64  # (3,) [φ_d, θ_d, ψ_d]
    thrust_rw_n: float  # lift rotors, total
    thrust_fw_n: float  # pusher
    vtol_state: VtolState
    alloc_mode: AllocationMode


@njit(cache=True)
def _hypot(x: float, y: float) -> float:
    """libm's hypot, the one ``np.hypot`` calls, at a tenth of its cost on scalars
    (``math.hypot`` has its own algorithm and rounds differently in ~0.5 % of cases)."""
    return math.hypot(x, y)


#: layout of :func:`_mc_kernel`'s parameter vector (packed from GuidanceParams)
_PV = PackedLayout("MC guidance parameters", [
    ("pos_p", 1, "pos_p_1_s"),
    ("vel_p", 1, "vel_p_1_s"),
    ("vel_i", 1, "vel_i_1_s2"),
    ("max_vh", 1, "max_horizontal_speed_m_s"),
    ("max_climb", 1, "max_climb_rate_m_s"),
    ("max_descent", 1, "max_descent_rate_m_s"),
    ("land_rate", 1, "landing_descent_rate_m_s"),
    ("land_slow_h", 1, "landing_slow_height_m"),
    ("alt_p", 1, "alt_p_1_s"),
    ("vz_p", 1, "vz_p_1_s"),
    ("vz_i", 1, "vz_i_1_s2"),
    ("max_acc", 1, "max_accel_m_s2"),
    ("a_max", 1, "horizontal acceleration limit (tilt and max_horizontal_accel_m_s2), m/s^2"),
])
_PV_POS_P: Final = _PV.offset("pos_p")
_PV_VEL_P: Final = _PV.offset("vel_p")
_PV_VEL_I: Final = _PV.offset("vel_i")
_PV_MAX_VH: Final = _PV.offset("max_vh")
_PV_MAX_CLIMB: Final = _PV.offset("max_climb")
_PV_MAX_DESCENT: Final = _PV.offset("max_descent")
_PV_LAND_RATE: Final = _PV.offset("land_rate")
_PV_LAND_SLOW_H: Final = _PV.offset("land_slow_h")
_PV_ALT_P: Final = _PV.offset("alt_p")
_PV_VZ_P: Final = _PV.offset("vz_p")
_PV_VZ_I: Final = _PV.offset("vz_i")
_PV_MAX_ACC: Final = _PV.offset("max_acc")
_PV_A_MAX: Final = _PV.offset("a_max")
_PV_N: Final = _PV.size


def _pack_mc(p: GuidanceParams) -> F64:
    pv = np.empty(_PV_N)
    pv[_PV_POS_P] = p.pos_p_1_s
    pv[_PV_VEL_P] = p.vel_p_1_s
    pv[_PV_VEL_I] = p.vel_i_1_s2
    pv[_PV_MAX_VH] = p.max_horizontal_speed_m_s
    pv[_PV_MAX_CLIMB] = p.max_climb_rate_m_s
    pv[_PV_MAX_DESCENT] = p.max_descent_rate_m_s
    pv[_PV_LAND_RATE] = p.landing_descent_rate_m_s
    pv[_PV_LAND_SLOW_H] = p.landing_slow_height_m
    pv[_PV_ALT_P] = p.alt_p_1_s
    pv[_PV_VZ_P] = p.vz_p_1_s
    pv[_PV_VZ_I] = p.vz_i_1_s2
    pv[_PV_MAX_ACC] = p.max_accel_m_s2
    pv[_PV_A_MAX] = min(G0_M_S2 * math.tan(math.radians(p.max_tilt_deg)),
                        p.max_horizontal_accel_m_s2)
    return pv


@njit(cache=True)
def _vertical_kernel(alt_sp_m: float, vz_sp: float, use_alt: bool, pos_d_m: float,
                     vel_d_m_s: float, vz_int: float, pv: F64, dt: float) -> tuple[float, float]:
    """Altitude (``use_alt``) or climb-rate loop -> (desired down acceleration, new
    integrator)."""
    if use_alt:
        vz_sp = -pv[_PV_ALT_P] * (alt_sp_m - (-pos_d_m))
    vz_sp = min(max(vz_sp, -pv[_PV_MAX_CLIMB]), pv[_PV_MAX_DESCENT])
    err = vz_sp - vel_d_m_s
    vz_int = min(max(vz_int + err * dt, -3.0), 3.0)
    az = pv[_PV_VZ_P] * err + pv[_PV_VZ_I] * vz_int
    az = min(max(az, -pv[_PV_MAX_ACC]), pv[_PV_MAX_ACC])
    return az, vz_int


@njit(cache=True)
def _mc_kernel(pos: F64, vel: F64, euler: F64, cmd_pos: F64, cmd_vel: F64, use_vel: bool,
               land: bool, on_ground: bool, psi: float, vel_int: F64, vz_int: float, pv: F64,
               dt: float, mass_kg: float) -> tuple[float, float, float, float]:
    """The MC loops: position (or the velocity command ``cmd_vel``) -> velocity ->
    acceleration -> (φ_d, θ_d, T_RW) at the held yaw ``psi``, plus the new altitude-loop
    integrator. Walks ``vel_int`` (3,) in place. NED m, m/s, rad, N."""
    # horizontal: position -> velocity (or a velocity command)
    if use_vel:
        vx_sp, vy_sp = cmd_vel[0], cmd_vel[1]
    else:
        vx_sp = pv[_PV_POS_P] * (cmd_pos[0] - pos[0])
        vy_sp = pv[_PV_POS_P] * (cmd_pos[1] - pos[1])
    sp = math.hypot(vx_sp, vy_sp)
    if sp > pv[_PV_MAX_VH]:
        scale = pv[_PV_MAX_VH] / sp
        vx_sp *= scale
        vy_sp *= scale
    ex, ey = vx_sp - vel[0], vy_sp - vel[1]
    vix, viy = vel_int[0], vel_int[1]
    ax = pv[_PV_VEL_P] * ex + pv[_PV_VEL_I] * vix
    ay = pv[_PV_VEL_P] * ey + pv[_PV_VEL_I] * viy
    a_max = pv[_PV_A_MAX]
    a_norm = math.hypot(ax, ay)
    if on_ground:
        vel_int[0] = 0.0
        vel_int[1] = 0.0
    elif a_norm < a_max:
        # conditional integration: no wind-up while the acceleration is limited (braking)
        vel_int[0] = min(max(vix + ex * dt, -5.0), 5.0)
        vel_int[1] = min(max(viy + ey * dt, -5.0), 5.0)
    # vertical
    if land:
        height = -pos[2]
        rate = (pv[_PV_LAND_RATE] if height < pv[_PV_LAND_SLOW_H] else pv[_PV_MAX_DESCENT])
        az, vz_int = _vertical_kernel(0.0, rate, False, pos[2], vel[2], vz_int, pv, dt)
    else:
        az, vz_int = _vertical_kernel(-cmd_pos[2], 0.0, True, pos[2], vel[2], vz_int, pv, dt)
    if on_ground and land:
        vz_int = min(vz_int, 0.0)
    # acceleration -> attitude (thrust along -z_b), limited tilt
    if a_norm > a_max:
        scale = a_max / a_norm
        ax *= scale
        ay *= scale
    c, s = math.cos(psi), math.sin(psi)
    ax_h = c * ax + s * ay
    ay_h = -s * ax + c * ay
    g_eff = G0_M_S2 - az
    theta_d = math.atan2(-ax_h, g_eff)
    phi_d = math.atan2(ay_h * math.cos(theta_d), g_eff)
    # the vertical share of the lift depends on the actual tilt, not the commanded one
    tilt = math.cos(euler[0]) * math.cos(euler[1])
    thrust = mass_kg * g_eff / max(tilt, 0.7)
    return phi_d, theta_d, thrust, vz_int


class Guidance:
    """Stateful outer loops. ``step`` once per control tick."""

    def __init__(self, params: GuidanceParams, mass_kg: float, dt_s: float):
        self.p = params
        self._zero3 = np.zeros(3)
        self.mass_kg = mass_kg
        self.dt_s = dt_s
        self.reset()

    @property
    def p(self) -> GuidanceParams:
        """The parameters; assigning new ones (a PARAM_SET in flight) takes effect at the
        next step."""
        return self._p

    @p.setter
    def p(self, params: GuidanceParams) -> None:
        self._p = params
        self._pv = _pack_mc(params)

    def reset(self, yaw_rad: float = 0.0, vtol: VtolState = VtolState.MC) -> None:
        self.state = vtol
        # started in a mode, not entered from another: no FW blending
        self.state_since_s = -math.inf
        self.time_s = 0.0
        self.vel_int = np.zeros(3)
        self.att_filt: F64 | None = None
        self.vz_int = 0.0
        self.hold_yaw_rad = yaw_rad
        self.psi_d_rad = yaw_rad
        self.airspeed_int = 0.0
        self.alt_int = 0.0
        self.back_int = 0.0
        self.transition_log: list[tuple[VtolState, float, float]] = []  # (state, t start, alt)
        self.hold_alt_m: float | None = None

    # ------------------------------------------------------------------ mode logic
    def _enter(self, state: VtolState, alt_m: float) -> None:
        self.state = state
        self.state_since_s = self.time_s
        self.transition_log.append((state, self.time_s, alt_m))

    def _update_mode(self, cmd: NavCommand, airspeed: float, alt_m: float) -> None:
        p = self.p
        s = self.state
        if s == VtolState.MC and cmd.vtol == VtolState.FW:
            self.hold_alt_m = alt_m
            self._enter(VtolState.TRANSITION_FW, alt_m)
        elif s == VtolState.TRANSITION_FW:
            if cmd.vtol == VtolState.MC:
                self._enter(VtolState.TRANSITION_MC, alt_m)
            elif airspeed >= p.transition_fw_airspeed_m_s:
                self.airspeed_int = 0.0
                self.alt_int = 0.0
                self._enter(VtolState.FW, alt_m)
        elif s == VtolState.FW and cmd.vtol == VtolState.MC:
            self.hold_alt_m = alt_m
            self.back_int = 0.0
            self._enter(VtolState.TRANSITION_MC, alt_m)
        elif s == VtolState.TRANSITION_MC:
            if airspeed < p.transition_mc_airspeed_m_s:
                self.vel_int[:] = 0.0
                self._enter(VtolState.MC, alt_m)
            elif cmd.vtol == VtolState.FW:
                self._enter(VtolState.TRANSITION_FW, alt_m)

    # ------------------------------------------------------------------ loops
    def step(
        self,
        pos_ned_m: F64,
        vel_ned_m_s: F64,
        euler_rad: F64,
        airspeed_m_s: float,
        cmd: NavCommand,
        on_ground: bool = False,
    ) -> Setpoint:
        """One outer-loop tick. Positions relative to home (NED, m); returns the setpoint."""
        self.time_s += self.dt_s
        alt_m = -float(pos_ned_m[2])
        self._update_mode(cmd, airspeed_m_s, alt_m)
        s = self.state
        if cmd.yaw_rad is not None and s == VtolState.MC:
            self.hold_yaw_rad = cmd.yaw_rad
        if s == VtolState.MC:
            sp = self._mc(pos_ned_m, vel_ned_m_s, euler_rad, cmd, on_ground)
        elif s == VtolState.TRANSITION_FW:
            sp = self._transition_fw(pos_ned_m, vel_ned_m_s, euler_rad)
        elif s == VtolState.FW:
            sp = self._fw(pos_ned_m, vel_ned_m_s, euler_rad, airspeed_m_s, cmd)
        else:
            sp = self._transition_mc(pos_ned_m, vel_ned_m_s, euler_rad, airspeed_m_s)
        self._filter_reference(sp, cmd)
        return sp

    def _filter_reference(self, sp: Setpoint, cmd: NavCommand) -> None:
        """Low-pass the loops' roll/pitch references (see ``attitude_ref_tau_s``)."""
        tau = self.p.attitude_ref_tau_s
        th = sp.theta_d_rad
        f = self.att_filt
        if f is None or tau <= 0.0:
            self.att_filt = th[0:2].copy()
            return
        if cmd.attitude_rad is None:
            a = self.dt_s / (tau + self.dt_s)
            f0, f1 = float(f[0]), float(f[1])
            f0 += a * (float(th[0]) - f0)
            f1 += a * (float(th[1]) - f1)
            f[0] = th[0] = f0
            f[1] = th[1] = f1
        else:  # an attitude program is the experiment's input: passed as it is
            f[0] = th[0]
            f[1] = th[1]

    def _vertical_thrust(self, alt_sp_m: float | None, vz_sp: float | None,
                         pos_ned_m: F64, vel_ned_m_s: F64, euler_rad: F64) -> tuple[float, float]:
        """Altitude/climb-rate loop -> (desired down acceleration, T_RW for level attitude)."""
        az, self.vz_int = _vertical_kernel(
            0.0 if alt_sp_m is None else alt_sp_m, 0.0 if vz_sp is None else vz_sp,
            vz_sp is None, float(pos_ned_m[2]), float(vel_ned_m_s[2]), self.vz_int, self._pv,
            self.dt_s)
        return az, self.mass_kg * (G0_M_S2 - az)

    def _mc(self, pos: F64, vel: F64, euler: F64, cmd: NavCommand, on_ground: bool) -> Setpoint:
        psi = self.hold_yaw_rad
        cmd_vel = cmd.vel_ned_m_s
        phi_d, theta_d, thrust, self.vz_int = _mc_kernel(
            pos, vel, euler, cmd.pos_ned_m, self._zero3 if cmd_vel is None else cmd_vel,
            cmd_vel is not None, cmd.land, on_ground, psi, self.vel_int, self.vz_int, self._pv,
            self.dt_s, self.mass_kg)
        self.psi_d_rad = psi
        if cmd.attitude_rad is not None:
            att = cmd.attitude_rad
            phi_d, theta_d, psi = float(att[0]), float(att[1]), float(att[2])
        return Setpoint(np.array([phi_d, theta_d, psi]), max(thrust, 0.0), 0.0,
                        VtolState.MC, AllocationMode.RW)

    def _hold_altitude_thrust(self, pos: F64, vel: F64, euler: F64) -> float:
        alt_sp = self.hold_alt_m if self.hold_alt_m is not None else -float(pos[2])
        _, thrust = self._vertical_thrust(alt_sp, None, pos, vel, euler)
        c = math.cos(float(euler[0])) * math.cos(float(euler[1]))
        return max(thrust / max(c, 0.7), 0.0)

    def _transition_fw(self, pos: F64, vel: F64, euler: F64) -> Setpoint:
        thrust_rw = self._hold_altitude_thrust(pos, vel, euler)
        return Setpoint(np.array([0.0, 0.0, self.psi_d_rad]), thrust_rw,
                        self.p.transition_pusher_thrust_n, VtolState.TRANSITION_FW,
                        AllocationMode.TRANSITION)

    def _transition_mc(self, pos: F64, vel: F64, euler: F64, airspeed: float) -> Setpoint:
        p = self.p
        # pitch up to bleed speed: PID on the airspeed above the target, limited to +-2 deg
        err = airspeed - p.transition_mc_airspeed_m_s
        self.back_int = min(max(self.back_int + err * self.dt_s, -50.0), 50.0)
        lim = math.radians(p.back_transition_pitch_max_deg)
        theta_d = min(max(p.back_transition_speed_p * err + p.back_transition_speed_i
                          * self.back_int, -lim), lim)
        thrust_rw = self._hold_altitude_thrust(pos, vel, euler)
        return Setpoint(np.array([0.0, theta_d, self.psi_d_rad]), thrust_rw, 0.0,
                        VtolState.TRANSITION_MC, AllocationMode.TRANSITION)

    def _fw(self, pos: F64, vel: F64, euler: F64, airspeed: float, cmd: NavCommand) -> Setpoint:
        p = self.p
        dt = self.dt_s
        v_sp = cmd.airspeed_m_s if cmd.airspeed_m_s is not None else p.cruise_airspeed_m_s
        # airspeed -> pusher thrust (PI)
        err_v = v_sp - airspeed
        self.airspeed_int = min(max(self.airspeed_int + err_v * dt, -20.0), 20.0)
        t_fw = min(max(p.airspeed_p_n_per_m_s * err_v + p.airspeed_i_n_per_m
                       * self.airspeed_int + p.drag_feedforward_n_s2_per_m2 * airspeed**2,
                       0.0), p.max_pusher_thrust_n)
        # altitude -> pitch (PI + climb-rate damping)
        alt = -float(pos[2])
        alt_sp = -float(cmd.pos_ned_m[2])
        err_h = alt_sp - alt
        self.alt_int = min(max(self.alt_int + err_h * dt, -30.0), 30.0)
        climb = -float(vel[2])
        lim = math.radians(p.fw_pitch_max_deg)
        theta_d = min(max(math.radians(p.fw_pitch_trim_deg) + p.alt_to_pitch_p_rad_per_m
                          * err_h + p.alt_to_pitch_i_rad_per_m_s * self.alt_int
                          - p.climb_to_pitch_d_rad_per_m_s * climb, -lim), lim)
        # course -> roll, or the roll program
        roll_lim = math.radians(p.fw_roll_max_deg)
        if cmd.attitude_rad is not None:
            phi_d, theta_d = float(cmd.attitude_rad[0]), float(cmd.attitude_rad[1])
        elif cmd.roll_program_rad is not None:
            phi_d = min(max(float(cmd.roll_program_rad), -roll_lim), roll_lim)
        else:
            chi_d = math.atan2(float(cmd.pos_ned_m[1]) - float(pos[1]),
                               float(cmd.pos_ned_m[0]) - float(pos[0]))
            chi = math.atan2(float(vel[1]), float(vel[0]))
            phi_d = min(max(p.course_to_roll_p * wrap_pi(chi_d - chi), -roll_lim), roll_lim)
        # yaw reference from the coordinated turn
        v_turn = max(airspeed, p.turn_min_airspeed_m_s)
        self.psi_d_rad = wrap_pi(self.psi_d_rad + G0_M_S2 * math.tan(phi_d) / v_turn * dt)
        since = self.time_s - self.state_since_s
        authority = 0.0 if p.fw_blend_s <= 0 else max(0.0, 1.0 - since / p.fw_blend_s)
        thrust_rw = 0.0
        mode = AllocationMode.FW
        if authority > 0.0:
            thrust_rw = authority * self._hold_altitude_thrust(pos, vel, euler)
            mode = AllocationMode.TRANSITION
        return Setpoint(np.array([phi_d, theta_d, self.psi_d_rad]), thrust_rw, t_fw,
                        VtolState.FW, mode)
