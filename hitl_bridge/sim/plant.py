"""The plant: rigid body + propulsion + aerodynamics + ground in one fixed-step RK4 kernel,
wrapped in a thin stateful shell that owns time, the wind model and the sensors.

Kernel (pure, numba): :func:`derivatives` sums the subsystems' forces and moments and calls the
rigid-body equations (MODEL.md eq. 1); :func:`step_kernel` advances one physics step: it
advances rotor speeds (exact first-order lag) and surfaces (rate and position limited) once, holds
them and the wind vector over the step, integrates x[0:13] with RK4 over ``n_sub`` sub-steps,
renormalizes the quaternion, and evaluates the outputs (forces, specific force, air data) at
the new state.  State, parameter and output layouts: :mod:`hitl_bridge.model.layout`.

Shell: :class:`Plant`.  Integer time, ``time_us = tick * dt_us``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from hitl_bridge.core.atmosphere import isa
from hitl_bridge.core.constants import RHO0_KG_M3
from hitl_bridge.core.geodesy import ned_to_geodetic
from hitl_bridge.core.measurements import (
    N_ACTUATORS,
    ActuatorInputError,
    ActuatorInputs,
    GroundTruth,
    SensorFrame,
)
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.rotations import euler_to_quat, quat_to_euler, quat_to_rotmat
from hitl_bridge.model.aerodynamics import aero_forces
from hitl_bridge.model.layout import (
    N_OUT,
    N_RIGID,
    N_ROTORS,
    N_SNAP,
    N_STATE,
    N_WIND,
    O_AIR_VEL,
    O_ALPHA,
    O_BETA,
    O_F_AERO,
    O_F_GROUND,
    O_F_PROP,
    O_M_AERO,
    O_M_GROUND,
    O_M_PROP,
    O_MAX_PEN,
    O_N_CONTACT,
    O_PRESS_PA,
    O_RHO,
    O_SPECIFIC,
    O_TEMP_K,
    O_THRUST,
    O_VA,
    O_VEL_NED,
    P_AERO_ON,
    P_G,
    P_GK,
    P_GN,
    P_GPTS,
    P_GROUND_ON,
    P_HOME_ALT,
    P_ISA_DT,
    P_MASS,
    P_PROP_ON,
    P_ROTOR,
    P_SURF_MAX,
    P_SURF_RATE,
    R_CM,
    R_STRIDE,
    SNAP_ALT,
    SNAP_LAT,
    SNAP_LON,
    SNAP_OUT,
    W_MOMENT,
    W_SCALE,
    X_OMEGA,
    X_POS,
    X_Q,
    X_ROTOR,
    X_SURF,
    X_VEL,
    pack_params,
    zero_wind,
)
from hitl_bridge.sim.battery import LIPO_OCV_V, S_VOLTAGE, Battery, step_rotors_kernel
from hitl_bridge.sim.ground import ground_forces
from hitl_bridge.sim.propulsion import motor_update, propulsion_forces
from hitl_bridge.sim.rigid_body import rigid_body_derivatives
from hitl_bridge.sim.sensors import SensorSuite
from hitl_bridge.sim.wind import OK as WIND_OK
from hitl_bridge.sim.wind import WindModel, wind_step

if TYPE_CHECKING:
    from hitl_bridge.sim.faults import FaultInjector, FaultSpec

F64 = NDArray[np.float64]


# --------------------------------------------------------------------------- kernels
@njit(cache=True)
def check_inputs(u: F64, p: F64) -> int:
    """Index of the first invalid actuator input (non-finite, throttle outside [0, 1],
    |deflection| > max_deflection), or -1 when all 8 are valid. u (8,)."""
    for i in range(N_ROTORS):
        if not (0.0 <= u[i] <= 1.0):  # also false for NaN
            return i
    for k in range(3):
        v = u[N_ROTORS + k]
        if not (abs(v) <= p[P_SURF_MAX + k]):
            return N_ROTORS + k
    return -1


@njit(cache=True)
def derivatives(x: F64, wind: F64, rho: float, p: F64, xdot: F64, out: F64) -> None:
    """d/dt x[0:13] into ``xdot[0:13]`` with rotor speeds and surfaces of ``x`` held.

    x (21,) state; wind (13,) wind vector (layout W_*); rho air density kg/m³; p parameters.
    ``out`` (40,) receives every subsystem's force and moment (FRD), thrusts, air data and the
    specific force (F_a + F_p + F_ground)/m (the accelerometer's truth; the paper's F_d = 0).
    """
    r = quat_to_rotmat(x[X_Q:X_Q + 4])
    vel = x[X_VEL:X_VEL + 3]
    omega = x[X_OMEGA:X_OMEGA + 3]
    f_a = out[O_F_AERO:O_F_AERO + 3]
    m_a = out[O_M_AERO:O_M_AERO + 3]
    f_p = out[O_F_PROP:O_F_PROP + 3]
    m_p = out[O_M_PROP:O_M_PROP + 3]
    f_g = out[O_F_GROUND:O_F_GROUND + 3]
    m_g = out[O_M_GROUND:O_M_GROUND + 3]
    aero_forces(vel, omega, r, x[X_SURF:X_SURF + 3], wind, rho, p, f_a, m_a, out)
    if p[P_AERO_ON] == 0.0:
        f_a[:] = 0.0
        m_a[:] = 0.0
    propulsion_forces(x[X_ROTOR:X_ROTOR + N_ROTORS], p, f_p, m_p,
                      out[O_THRUST:O_THRUST + N_ROTORS], out[O_AIR_VEL:O_AIR_VEL + 3])
    if p[P_PROP_ON] == 0.0:
        f_p[:] = 0.0
        m_p[:] = 0.0
    ground_forces(x[X_POS:X_POS + 3], vel, omega, r, p, f_g, m_g, out)
    if p[P_GROUND_ON] == 0.0:
        f_g[:] = 0.0
        m_g[:] = 0.0
    f = np.empty(3)
    m = np.empty(3)
    inv_m = 1.0 / p[P_MASS]
    for k in range(3):
        f[k] = f_a[k] + f_p[k] + f_g[k]
        m[k] = m_a[k] + m_p[k] + m_g[k] + wind[W_MOMENT + k]
        out[O_SPECIFIC + k] = f[k] * inv_m
    rigid_body_derivatives(x, r, f, m, p, xdot)
    for i in range(3):
        out[O_VEL_NED + i] = xdot[X_POS + i]


@njit(cache=True)
def surface_update(x: F64, u: F64, p: F64, dt_s: float) -> None:
    """Move the surfaces x[18:21] toward their commands u[5:8], rate and position limited."""
    for k in range(3):
        step = p[P_SURF_RATE + k] * dt_s
        d = min(step, max(-step, u[N_ROTORS + k] - x[X_SURF + k]))
        lim = p[P_SURF_MAX + k]
        x[X_SURF + k] = min(lim, max(-lim, x[X_SURF + k] + d))


@njit(cache=True)
def air_density(x: F64, p: F64, out: F64) -> float:
    """ISA density at the vehicle's altitude (home altitude − pos_d); fills T and p in ``out``."""
    t_k, p_pa, rho = isa(p[P_HOME_ALT] - x[X_POS + 2], p[P_ISA_DT])
    out[O_TEMP_K] = t_k
    out[O_PRESS_PA] = p_pa
    out[O_RHO] = rho
    return float(rho)


@njit(cache=True)
def step_kernel(x: F64, u: F64, wind: F64, p: F64, dt_s: float, n_sub: int, ws: F64,
                out: F64, voltage_scale: float = 1.0) -> int:
    """One physics step in place on ``x`` (21,); returns -1, or the index of an invalid input
    in ``u`` (8,) and then leaves ``x`` and ``out`` untouched.

    wind (13,) is held over the step; ws (5, 21) is scratch; out (40,) gets the outputs at the
    new state.
    """
    bad = check_inputs(u, p)
    if bad >= 0:
        return bad
    motor_update(x, u, p, voltage_scale)
    surface_update(x, u, p, dt_s)
    rho = air_density(x, p, out)
    h = dt_s / n_sub
    k1, k2, k3, k4, xs = ws[0], ws[1], ws[2], ws[3], ws[4]
    for i in range(N_RIGID, N_STATE):
        xs[i] = x[i]
    for _ in range(n_sub):
        derivatives(x, wind, rho, p, k1, out)
        for i in range(N_RIGID):
            xs[i] = x[i] + 0.5 * h * k1[i]
        derivatives(xs, wind, rho, p, k2, out)
        for i in range(N_RIGID):
            xs[i] = x[i] + 0.5 * h * k2[i]
        derivatives(xs, wind, rho, p, k3, out)
        for i in range(N_RIGID):
            xs[i] = x[i] + h * k3[i]
        derivatives(xs, wind, rho, p, k4, out)
        for i in range(N_RIGID):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        n = math.sqrt(x[X_Q] ** 2 + x[X_Q + 1] ** 2 + x[X_Q + 2] ** 2 + x[X_Q + 3] ** 2)
        for i in range(4):
            x[X_Q + i] /= n
    derivatives(x, wind, rho, p, k1, out)  # outputs at the new state
    return -1


#: :func:`plant_tick`'s return value for a wind-model error: this plus the wind's status
WIND_ERROR = 100


@njit(cache=True)
def plant_tick(x: F64, u: F64, p: F64, dt_s: float, n_sub: int, ws_flat: F64, out: F64,
               w_state: F64, w_p: F64, w_noise: F64, w_k: int, time_us: int, w_out: F64,
               b_pb: F64, b_st: F64, c_m: F64, v_ref: float) -> int:
    """The whole of :meth:`Plant.step` in one compiled call, for the default wind model and
    no faults: the input check, the wind model's step (:func:`~hitl_bridge.sim.wind.wind_step`
    on its arrays, noise row ``w_k``), the battery's voltage scale, :func:`step_kernel` and the
    pack's draw — the same operations in the same order as the Python shell, so bit for bit
    the same result. Returns -1 (stepped), the index (0-7) of an invalid input in ``u``
    (nothing changed) or :data:`WIND_ERROR` + the wind kernel's status (nothing changed but
    the wind's output array). ``ws_flat``: the scratch of :func:`step_kernel` flattened (a
    one-dimensional argument is dispatched in half the time of a two-dimensional one)."""
    bad = check_inputs(u, p)
    if bad >= 0:
        return bad
    vn = out[O_VEL_NED]
    ve = out[O_VEL_NED + 1]
    vd = out[O_VEL_NED + 2]
    status = wind_step(w_state, w_p, w_noise, w_k, time_us, out[O_VA], -x[X_POS + 2],
                       math.sqrt(vn * vn + ve * ve + vd * vd), w_out)
    if status != WIND_OK:
        return WIND_ERROR + status
    scale = 1.0
    if v_ref > 0.0:
        scale = b_st[S_VOLTAGE] / v_ref
        if 1.0 < scale:  # Python's min(scale, 1.0), NaN included
            scale = 1.0
    step_kernel(x, u, w_out, p, dt_s, n_sub, ws_flat.reshape((5, N_STATE)), out, scale)
    step_rotors_kernel(x[X_ROTOR:X_ROTOR + N_ROTORS], c_m, dt_s, b_pb, b_st, LIPO_OCV_V)
    return -1


@njit(cache=True)
def truth_snapshot(x: F64, out: F64, lat0_deg: float, lon0_deg: float, alt0_m: float) -> F64:
    """Fresh array (13 + 40 + 3,): x[0:13], ``out``, then (lat deg, lon deg, alt m) of the
    position via the WGS-84 NED -> geodetic conversion about home."""
    snap = np.empty(N_SNAP)
    for i in range(N_RIGID):
        snap[i] = x[i]
    for i in range(N_OUT):
        snap[SNAP_OUT + i] = out[i]
    lat, lon, alt = ned_to_geodetic(x[X_POS], x[X_POS + 1], x[X_POS + 2], lat0_deg, lon0_deg,
                                    alt0_m)
    snap[SNAP_LAT] = lat
    snap[SNAP_LON] = lon
    snap[SNAP_ALT] = alt
    return snap


# --------------------------------------------------------------------------- shell
def _vec(value: ArrayLike, n: int, name: str) -> F64:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {value!r}")
    return arr.copy()


class WindSource(Protocol):
    """What the plant takes its wind from (:class:`~hitl_bridge.sim.wind.WindModel`,
    :class:`StillAir`, a test's own): ``step`` returns the (N_WIND,) wind vector of
    :mod:`hitl_bridge.model.layout` held over the physics step."""

    def reset(self) -> None: ...

    def step(self, time_us: int, airspeed_m_s: float, height_agl_m: float,
             ground_speed_m_s: float) -> F64: ...


class SensorSource(Protocol):
    """What the plant samples its sensors from (:class:`~hitl_bridge.sim.sensors.SensorSuite`,
    :class:`NoSensors`): one :class:`SensorFrame` of the truth at ``tick``."""

    def reset(self) -> None: ...

    def sample(self, truth: GroundTruth, tick: int) -> SensorFrame: ...


class PlantReset(TypedDict, total=False):
    """Keyword arguments of :meth:`Plant.reset` (a scenario's initial state, kept by the run
    to reset the plant on each link epoch)."""

    pos_ned_m: ArrayLike
    euler_rad: ArrayLike
    vel_b_m_s: ArrayLike
    omega_frd_rad_s: ArrayLike
    on_ground: bool
    rotor_rad_s: ArrayLike | None
    surfaces_rad: ArrayLike | None


class StillAir:
    """Stand-in wind model (calm air, no disturbance) when none is composed."""

    def __init__(self) -> None:
        self._w = np.zeros(N_WIND)
        self._w[W_SCALE] = 1.0

    def reset(self) -> None:
        pass

    def step(self, time_us: int, airspeed_m_s: float, height_agl_m: float,
             ground_speed_m_s: float) -> F64:
        return self._w


class Plant:
    """The simulated vehicle in its environment.

    ``Plant(vehicle, sim, rng, substeps=1)``: ``rng`` spawns one child generator each for the
    wind model and the sensor suite. Physics at ``sim.physics_rate_hz``; ``substeps`` RK4
    sub-steps per physics step (actuators and wind held over the whole step). ``wind_model`` /
    ``sensor_suite`` replace the default :class:`~hitl_bridge.sim.wind.WindModel` /
    ``SensorSuite`` (tests inject :class:`StillAir` and :class:`NoSensors`).

    Attributes for logging (float64 views, updated in place every step; copy to keep):
    :attr:`x` the state (layout in :mod:`hitl_bridge.model.layout`), :attr:`outputs` (forces,
    moments, thrusts, air data).
    """

    def __init__(self, vehicle: VehicleParams, sim: SimParams, rng: np.random.Generator,
                 *, substeps: int = 1, wind_model: WindSource | None = None,
                 sensor_suite: SensorSource | None = None):
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        self.vehicle = vehicle
        self.sim = sim
        self.dt_us = sim.dt_us
        self.dt_s = self.dt_us * 1e-6
        self.substeps = int(substeps)
        self.p = pack_params(vehicle, sim, self.dt_s)
        wind_rng, sensor_rng = rng.spawn(2)
        self._wind: WindSource = (wind_model if wind_model is not None
                                  else WindModel(sim.wind, sim.physics_rate_hz, wind_rng))
        self._sensors: SensorSource = (sensor_suite if sensor_suite is not None
                                       else _make_sensors(sim, sensor_rng))
        self.x = np.zeros(N_STATE)
        self.outputs = np.zeros(N_OUT)
        self.wind_vector = np.zeros(N_WIND)
        self.wind_vector[W_SCALE] = 1.0
        self._ws = np.zeros((5, N_STATE))
        self._ws_flat = self._ws.reshape(-1)  # the same memory
        self._xdot = np.zeros(N_STATE)
        self.tick = 0
        self._truth: GroundTruth | None = None
        self._snap: F64 | None = None  #: :meth:`truth_snapshot` of this tick, once built
        self.battery = Battery(vehicle.battery, vehicle.powertrain)
        self._c_m = np.array([self.p[P_ROTOR + i * R_STRIDE + R_CM] for i in range(N_ROTORS)])
        self._speed_reference_v = (0.0 if vehicle.model == "paper"  # eq. 3 as written
                                   else float(vehicle.powertrain.speed_reference_voltage_v))
        #: the plant's faults (:mod:`hitl_bridge.sim.faults`); None until one is scheduled,
        #: and then the step is the same computation as before, bit for bit
        self.faults: FaultInjector | None = None
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self, pos_ned_m: ArrayLike = (0.0, 0.0, 0.0),
              euler_rad: ArrayLike = (0.0, 0.0, 0.0),
              vel_b_m_s: ArrayLike = (0.0, 0.0, 0.0),
              omega_frd_rad_s: ArrayLike = (0.0, 0.0, 0.0),
              on_ground: bool = False,
              rotor_rad_s: ArrayLike | None = None,
              surfaces_rad: ArrayLike | None = None) -> None:
        """Set the state and time 0; reset the wind model and the sensors.

        pos_ned_m (3,) from home; euler_rad (3,) ZYX [φ, θ, ψ]; vel_b_m_s (3,) FRD;
        omega_frd_rad_s (3,); rotor_rad_s (5,) initial rotor speeds (default 0);
        surfaces_rad (3,) initial aileron, right, left ruddervator. With ``on_ground`` the
        down position is replaced so that the lowest contact point rests at the static
        compression m g / (n k) (exact for gear symmetric about the centre of mass).
        Raises ``ValueError`` for non-finite or misshapen arguments.
        """
        pos = _vec(pos_ned_m, 3, "pos_ned_m")
        eul = _vec(euler_rad, 3, "euler_rad")
        x = np.zeros(N_STATE)
        x[X_POS:X_POS + 3] = pos
        x[X_VEL:X_VEL + 3] = _vec(vel_b_m_s, 3, "vel_b_m_s")
        x[X_Q:X_Q + 4] = euler_to_quat(eul[0], eul[1], eul[2])
        x[X_OMEGA:X_OMEGA + 3] = _vec(omega_frd_rad_s, 3, "omega_frd_rad_s")
        if rotor_rad_s is not None:
            x[X_ROTOR:X_ROTOR + N_ROTORS] = _vec(rotor_rad_s, N_ROTORS, "rotor_rad_s")
        if surfaces_rad is not None:
            x[X_SURF:X_SURF + 3] = _vec(surfaces_rad, 3, "surfaces_rad")
        if on_ground:
            n_pts = int(self.p[P_GN])
            pts = self.p[P_GPTS:P_GPTS + 3 * n_pts].reshape(n_pts, 3)
            r = quat_to_rotmat(x[X_Q:X_Q + 4])
            lowest = float(np.max(pts @ r[2]))
            static = self.p[P_MASS] * self.p[P_G] / (n_pts * self.p[P_GK])
            x[X_POS + 2] = static - lowest
        self.x[:] = x
        self.tick = 0
        self.battery.reset()
        self._wind.reset()
        self._sensors.reset()
        if self.faults is not None:
            self.faults.reset()
        self.wind_vector = zero_wind()
        self._evaluate()

    def _evaluate(self) -> None:
        rho = air_density(self.x, self.p, self.outputs)
        derivatives(self.x, self.wind_vector, rho, self.p, self._xdot, self.outputs)
        self._truth = None
        self._snap = None

    def step(self, u: ActuatorInputs) -> None:
        """Advance one physics step (dt_us) with the inputs held (zero-order hold).

        ``u.values`` (8,): throttles 1-5 in [0, 1], aileron / right / left ruddervator in rad
        within ±max_deflection. Raises :class:`ActuatorInputError` for a non-finite or
        out-of-range input before any state (plant, wind, time) changes.
        """
        vals = u.values
        if vals.shape != (N_ACTUATORS,) or vals.dtype != np.float64:
            vals = np.ascontiguousarray(vals, dtype=np.float64)
            if vals.shape != (N_ACTUATORS,):
                raise ValueError(f"ActuatorInputs.values must have shape (8,), got {vals.shape}")
        out = self.outputs
        x = self.x
        faults = self.faults
        wind_model = self._wind
        if faults is None and type(wind_model) is WindModel:
            self._fast_step(vals, wind_model)
            return
        bad = check_inputs(vals, self.p)
        if bad >= 0:
            self._raise_input(bad, float(vals[bad]))
        if faults is not None:
            faults.update(self.tick * self.dt_us)
            vals = faults.actuators(vals, x)
        vn, ve, vd = out[O_VEL_NED], out[O_VEL_NED + 1], out[O_VEL_NED + 2]
        wind = self._wind.step(self.tick * self.dt_us, float(out[O_VA]), float(-x[X_POS + 2]),
                               math.sqrt(vn * vn + ve * ve + vd * vd))
        if wind.shape != (N_WIND,) or wind.dtype != np.float64:
            raise TypeError(f"wind model returned {wind.dtype} {wind.shape}, "
                            "expected float64 (13,)")
        self.wind_vector = wind  # held over the step; kept for logging
        v_ref = self._speed_reference_v
        scale = 1.0 if v_ref <= 0.0 else min(self.battery.voltage_v / v_ref, 1.0)
        step_kernel(x, vals, wind, self.p, self.dt_s, self.substeps, self._ws, out, scale)
        self.battery.step_rotors(x[X_ROTOR:X_ROTOR + N_ROTORS], self._c_m, self.dt_s)
        self.tick += 1
        self._truth = None
        self._snap = None

    def _fast_step(self, vals: F64, wind_model: WindModel) -> None:
        """:meth:`step` as one compiled call (:func:`plant_tick`): the default wind model and
        no faults, the common case; the same result bit for bit."""
        w_state, w_p, w_noise, w_k, w_out = wind_model.kernel_step_args()
        b_pb, b_st = self.battery.arrays()
        time_us = self.tick * self.dt_us
        status = plant_tick(self.x, vals, self.p, self.dt_s, self.substeps, self._ws_flat,
                            self.outputs, w_state, w_p, w_noise, w_k, time_us, w_out, b_pb,
                            b_st, self._c_m, self._speed_reference_v)
        if status != -1:
            if status < WIND_ERROR:
                self._raise_input(status, float(vals[status]))
            out, x = self.outputs, self.x
            vn, ve, vd = out[O_VEL_NED], out[O_VEL_NED + 1], out[O_VEL_NED + 2]
            wind_model.raise_status(status - WIND_ERROR, time_us, float(out[O_VA]),
                                    float(-x[X_POS + 2]), math.sqrt(vn * vn + ve * ve + vd * vd))
        wind_model.advance()
        self.wind_vector = w_out  # held over the step; kept for logging
        self.tick += 1
        self._truth = None
        self._snap = None

    def _raise_input(self, index: int, value: float) -> None:
        if index < N_ROTORS:
            allowed = "a throttle in [0, 1]"
        else:
            lim = math.degrees(self.p[P_SURF_MAX + index - N_ROTORS])
            allowed = f"a finite deflection within +-{lim:g} deg (in rad)"
        raise ActuatorInputError(index, value, allowed)

    # ------------------------------------------------------------------ outputs
    @property
    def time_us(self) -> int:
        return self.tick * self.dt_us

    @property
    def specific_force_frd_m_s2(self) -> F64:
        """(F_a + F_p + F_ground) / m at the current state, FRD m/s² (copy)."""
        return self.outputs[O_SPECIFIC:O_SPECIFIC + 3].copy()

    @property
    def rotor_speeds_rad_s(self) -> F64:
        """Rotor speeds (5,): lift 1-4 (PX4 quad-X order), pusher, rad/s (copy)."""
        return self.x[X_ROTOR:X_ROTOR + N_ROTORS].copy()

    @property
    def thrusts_n(self) -> F64:
        """Rotor thrusts (5,), N (copy)."""
        return self.outputs[O_THRUST:O_THRUST + N_ROTORS].copy()

    @property
    def surfaces_rad(self) -> F64:
        """Surface positions (3,): aileron, right, left ruddervator, rad (copy)."""
        return self.x[X_SURF:X_SURF + 3].copy()

    def forces_frd_n(self) -> dict[str, F64]:
        """Forces and moments of each subsystem at the current state, FRD (copies)."""
        o = self.outputs
        return {
            "aero_force_n": o[O_F_AERO:O_F_AERO + 3].copy(),
            "prop_force_n": o[O_F_PROP:O_F_PROP + 3].copy(),
            "ground_force_n": o[O_F_GROUND:O_F_GROUND + 3].copy(),
            "aero_moment_n_m": o[O_M_AERO:O_M_AERO + 3].copy(),
            "prop_moment_n_m": o[O_M_PROP:O_M_PROP + 3].copy(),
            "ground_moment_n_m": o[O_M_GROUND:O_M_GROUND + 3].copy(),
        }

    @property
    def on_ground(self) -> bool:
        return bool(self.outputs[O_N_CONTACT] > 0)

    @property
    def ground_penetration_m(self) -> float:
        """Deepest contact-point penetration, m (negative: lowest point's height above ground)."""
        return float(self.outputs[O_MAX_PEN])

    def euler_rad(self) -> F64:
        """ZYX Euler angles [φ, θ, ψ] (3,), rad."""
        return np.asarray(quat_to_euler(self.x[X_Q:X_Q + 4]))

    def truth(self) -> GroundTruth:
        """The true state at the current tick (built once per tick, arrays are copies)."""
        if self._truth is None:
            self._truth = self._build_truth(self.truth_snapshot())
        return self._truth

    def truth_snapshot(self) -> F64:
        """The flat array behind :meth:`truth`'s arrays (13 + 40 + 3,): the state x, the
        outputs, then (lat deg, lon deg, alt m); see :func:`truth_snapshot`. Built once per
        tick, before and without the :class:`GroundTruth` (the simulator's link and the
        sensors read only this). Do not modify."""
        snap = self._snap
        if snap is None:
            home = self.sim.home
            # one numba call, one allocation; the truth's array fields are views of it
            snap = self._snap = truth_snapshot(self.x, self.outputs, home.lat_deg,
                                               home.lon_deg, home.alt_msl_m)
        return snap

    def _build_truth(self, snap: F64) -> GroundTruth:
        b = SNAP_OUT
        va = float(snap[b + O_VA])
        return GroundTruth(
            time_us=self.tick * self.dt_us,
            pos_ned_m=snap[X_POS:X_POS + 3],
            vel_ned_m_s=snap[b + O_VEL_NED:b + O_VEL_NED + 3],
            q_wxyz=snap[X_Q:X_Q + 4],
            omega_frd_rad_s=snap[X_OMEGA:X_OMEGA + 3],
            accel_frd_m_s2=snap[b + O_SPECIFIC:b + O_SPECIFIC + 3],
            lat_deg=float(snap[SNAP_LAT]),
            lon_deg=float(snap[SNAP_LON]),
            alt_msl_m=float(snap[SNAP_ALT]),
            air_vel_frd_m_s=snap[b + O_AIR_VEL:b + O_AIR_VEL + 3],
            airspeed_m_s=va,
            indicated_airspeed_m_s=va * math.sqrt(float(snap[b + O_RHO]) / RHO0_KG_M3),
            alpha_rad=float(snap[b + O_ALPHA]),
            beta_rad=float(snap[b + O_BETA]),
            on_ground=bool(snap[b + O_N_CONTACT] > 0),
        )

    def sample_sensors(self) -> SensorFrame:
        """The sensor suite's samples for the current tick (of :meth:`truth_snapshot` for the
        stock :class:`~hitl_bridge.sim.sensors.SensorSuite`, else of :meth:`truth`), with the
        active sensor faults applied."""
        faults = self.faults
        if faults is not None:
            faults.update(self.tick * self.dt_us)  # before: a noise fault acts inside
        sensors = self._sensors
        frame: SensorFrame = (sensors.sample_snapshot(self.truth_snapshot(), self.tick)
                              if type(sensors) is SensorSuite
                              else sensors.sample(self.truth(), self.tick))
        if faults is not None:
            faults.sensors(frame)
        return frame

    @property
    def sensor_suite(self) -> SensorSource:
        """The sensor suite (what :meth:`sample_sensors` samples)."""
        return self._sensors

    def fault_injector(self) -> FaultInjector:
        """The plant's :class:`~hitl_bridge.sim.faults.FaultInjector`, created on first use."""
        if self.faults is None:
            from hitl_bridge.sim.faults import FaultInjector

            self.faults = FaultInjector(self)
        return self.faults

    def schedule_faults(self, specs: Sequence[FaultSpec]) -> None:
        """Schedule a scenario's faults (nothing happens, and nothing is created, for none)."""
        for spec in specs:
            self.fault_injector().schedule(spec)


# --------------------------------------------------------------------------- composition
class NoSensors:
    """Stand-in sensor suite that samples nothing (frames carry only the time)."""

    def reset(self) -> None:
        pass

    def sample(self, truth: GroundTruth, tick: int) -> SensorFrame:
        return SensorFrame(time_us=truth.time_us)


def _make_sensors(sim: SimParams, rng: np.random.Generator) -> SensorSource:
    return SensorSuite(sim, rng)


__all__: Sequence[str] = (
    "Plant", "PlantReset", "SensorSource", "WindSource", "StillAir", "NoSensors",
    "check_inputs", "derivatives", "step_kernel", "air_density", "zero_wind",
)
