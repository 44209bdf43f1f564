"""The stand-in autopilot: estimator -> modes and outer loops -> attitude law -> allocation.

One object that turns sensor measurements into actuator commands, in the order of the paper's
Figure 2::

    estimate = estimator.update(frame)                      # sensors alone (or ground truth)
    nav      = commander.step(CommanderInputs(t, estimate ...))  # mission or ground station
    setpoint = guidance.step(estimate, nav)                 # Θ_d, T_RW, T_FW, VTOL state
    M_c      = attitude.step(AttitudeInput(Θ, ω, Θ_d ...))  # FxTDO-FxTISMC, NDI or FTDO-NTSMC
    u        = allocator.solve([M_c, T_RW], q̄, mode)        # WLS, eqs. 52-58
    outputs  = channel_map.encode_actuators(u)              # PX4 channel order, normalized

Bad input policy: a non-finite measurement never produces a non-finite command. The estimator
rejects such samples; if anything downstream still refuses (the attitude law raises
:class:`AttitudeInputError`, the allocator a ``ValueError``) or produces a non-finite value, the
autopilot holds its last valid command, counts the event in :attr:`invalid_steps` and logs it
once.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol, TypedDict

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.autopilot.allocation import (
    AllocationMode,
    AllocatorParams,
    WlsAllocator,
    effectiveness_into,
    throttle_to_thrust,
)
from hitl_bridge.autopilot.attitude.controller import (
    AttitudeController,
    AttitudeInput,
    AttitudeInputError,
    ControllerConfig,
    make_controller,
)
from hitl_bridge.autopilot.commander.commander import FlightMode
from hitl_bridge.autopilot.commander.failsafe import (
    Failsafe,
    FailsafeEvent,
    FailsafeMonitor,
    FailsafeParams,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.commander.land_detector import GroundContact, LandDetectorParams
from hitl_bridge.autopilot.commander.mission import PaperMission, PaperMissionParams
from hitl_bridge.autopilot.estimation.estimator import (
    Estimator,
    EstimatorParams,
    IdealEstimator,
    StateEstimate,
)
from hitl_bridge.autopilot.guidance import (
    Guidance,
    GuidanceParams,
    NavCommand,
    Setpoint,
    VtolState,
)
from hitl_bridge.core import config
from hitl_bridge.core.atmosphere import isa
from hitl_bridge.core.config import register_kind
from hitl_bridge.core.constants import G0_M_S2
from hitl_bridge.core.measurements import ActuatorInputs, GroundTruth, SensorFrame
from hitl_bridge.core.outputs import ChannelMap, OutputMapConfig
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.paths import DEFAULT_OUTPUTS, resolve_config
from hitl_bridge.core.rotations import quat_to_rotmat
from hitl_bridge.model.aerodynamics import aero_forces
from hitl_bridge.model.layout import N_OUT, O_VA, pack_params, zero_wind

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


@register_kind("autopilot")
@dataclass(frozen=True, kw_only=True)
class AutopilotParams:
    """``kind: autopilot``: what the stand-in runs besides the attitude law."""

    #: "sensors": the HITL-like estimator on the noisy sensors; "ideal": ground truth
    estimator: Literal["sensors", "ideal"] = "sensors"
    estimator_gains: EstimatorParams = field(default_factory=EstimatorParams)
    guidance: GuidanceParams = field(default_factory=GuidanceParams)
    allocator: AllocatorParams = field(default_factory=AllocatorParams)
    mission: PaperMissionParams = field(default_factory=PaperMissionParams)
    land_detector: LandDetectorParams = field(default_factory=LandDetectorParams)
    #: failure detection and failsafes (lift-motor loss, airspeed sensor, position loss)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)
    #: channel map shared with the link layer
    outputs: str = DEFAULT_OUTPUTS

    def config_references(self) -> list[config.Reference]:
        """The output map file (checked by ``hitl-bridge check-config``)."""
        return [config.Reference("outputs", resolve_config(self.outputs), OutputMapConfig)]


class Commander(Protocol):
    """Whatever decides where to fly: the paper's mission or a ground station's commands.
    ``step`` takes one tick's :class:`CommanderInputs` (built by the autopilot) and returns
    None while disarmed (all outputs zero)."""

    def step(self, inputs: CommanderInputs) -> NavCommand | None: ...


class AutopilotReset(TypedDict, total=False):
    """Keyword arguments of :meth:`StandInAutopilot.reset` (a scenario's initial flight mode
    and state, kept by the run to reset the autopilot on each link epoch)."""

    vtol: VtolState
    yaw_rad: float
    landed: bool
    trim_inputs: F64 | None
    pos_ned_m: F64 | None
    vel_ned_m_s: F64 | None


class MissionCommander:
    """The paper's full mission, armed from t = 0, disarmed once it has landed."""

    def __init__(self, mission: PaperMission):
        self.mission = mission

    def step(self, inputs: CommanderInputs) -> NavCommand | None:
        cmd = self.mission.step(inputs.t_s, inputs.pos_ned_m, inputs.vel_ned_m_s,
                                inputs.vtol_state, inputs.landed)
        return None if self.mission.done else cmd


class FixedCommander:
    """A constant navigation command (step tests, hover, cruise)."""

    def __init__(self, cmd: NavCommand):
        self.cmd = cmd

    def step(self, inputs: CommanderInputs) -> NavCommand | None:
        return self.cmd


@njit(cache=True)
def aero_moment_estimate(vel_ned: F64, q: F64, omega: F64, rho: float, p: F64, calm: F64,
                         zero3: F64, force: F64, moment: F64, out: F64) -> float:
    """Model aerodynamic moment M_a(x̂) (3,) N m FRD into ``moment``, without control-surface
    terms, for NDI's model term: the vehicle's own aerodynamic model (the plant's equations,
    stall blending included, nominal coefficients, still air assumed) evaluated on the
    estimated velocity, attitude and rates. Returns q̄ (Pa) of the same air data.
    ``p``: the packed vehicle parameters; ``calm``: a zero wind vector (coefficient scale 1)."""
    r = quat_to_rotmat(q)
    v_b = np.empty(3)
    for i in range(3):
        v_b[i] = r[0, i] * vel_ned[0] + r[1, i] * vel_ned[1] + r[2, i] * vel_ned[2]
    aero_forces(v_b, omega, r, zero3, calm, rho, p, force, moment, out)
    va: float = out[O_VA]
    return 0.5 * rho * va * va


@njit(cache=True)
def _throttle(thrust_n: float, c_t: float, k_m: float, k_b: float) -> float:
    """:func:`~hitl_bridge.autopilot.allocation.thrust_to_throttle` for a finite thrust, the
    same operations (Python's max/min spelled out, so that they pick the same operand)."""
    t = 0.0 if 0.0 > thrust_n else thrust_n
    delta = (math.sqrt(t / c_t) - k_b) / k_m
    delta = 0.0 if 0.0 > delta else delta
    return 1.0 if 1.0 < delta else delta


@njit(cache=True)
def allocation_outputs(p_alloc: F64, q_bar_pa: float, u: F64, moment: F64, thrust_fw_n: float,
                       pusher_on: bool, motors: F64, b_out: F64, shortfall: F64,
                       out: F64) -> bool:
    """After the allocation: ``shortfall`` (3,) = B(q̄) u - M_c (N m FRD, B into ``b_out``
    (4, 7)) and the plant inputs ``out`` (8,): lift throttles from u's thrusts (N), the pusher
    throttle for ``thrust_fw_n`` (0 unless ``pusher_on``), u's deflections (rad).
    ``motors`` = [c_T, k_m, k_b] of the lift motor, then of the pusher. Returns False (``out``
    incomplete) if a thrust is not finite: the caller raises."""
    effectiveness_into(p_alloc, q_bar_pa, b_out)
    shortfall[:] = b_out[0:3] @ u - moment
    if not math.isfinite(thrust_fw_n):
        return False
    for i in range(4):
        if not math.isfinite(u[3 + i]):
            return False
        out[i] = _throttle(u[3 + i], motors[0], motors[1], motors[2])
    out[4] = _throttle(thrust_fw_n, motors[3], motors[4], motors[5]) if pusher_on else 0.0
    for i in range(3):
        out[5 + i] = u[i]
    return True


@njit(cache=True)
def all_finite(x: F64) -> bool:
    """True if every element of ``x`` is finite."""
    for v in x.flat:
        if not math.isfinite(v):
            return False
    return True


class StandInAutopilot:
    """The software flight controller of loopback runs. ``step`` once per HIL_SENSOR tick."""

    def __init__(self, vehicle: VehicleParams, sim: SimParams, params: AutopilotParams,
                 controller: ControllerConfig | str | Path, commander: Commander | None = None):
        self.vehicle = vehicle
        self.sim = sim
        self.params = params
        self.dt_s = sim.dt_us * 1e-6
        self.J = vehicle.inertia.matrix()
        if isinstance(controller, str | Path):
            controller = config.load(resolve_config(controller), ControllerConfig)
        self.controller_config = controller
        self.controller_name = controller.type
        self.attitude: AttitudeController = make_controller(controller, self.J, self.dt_s)
        self.estimator: Estimator | None = None
        self.ideal: IdealEstimator | None = None
        if params.estimator == "sensors":
            self.estimator = Estimator(sim, params.estimator_gains)
        else:
            self.ideal = IdealEstimator(sim)
        self.guidance = Guidance(params.guidance, vehicle.mass_kg, self.dt_s)
        self.allocator = WlsAllocator(vehicle, params.allocator, self.dt_s)
        self.channel_map = ChannelMap(
            config.load(resolve_config(params.outputs), OutputMapConfig), vehicle
        )
        self.commander: Commander = commander or MissionCommander(PaperMission(params.mission))
        self._p_model = pack_params(vehicle, sim, self.dt_s)
        self._calm = zero_wind()
        self._zero3 = np.zeros(3)
        self._force = np.zeros(3)
        self._aero_out = np.zeros(N_OUT)
        self._m_aero = np.zeros(3)
        self._v_c = np.zeros(4)
        self._B = np.zeros((4, 7))
        self._shortfall = np.zeros(3)
        lift, pusher = vehicle.propulsion.lift_motor, vehicle.propulsion.pusher_motor
        self._motors = np.array([lift.c_t_n_per_rad_s2, lift.k_m_rad_s, lift.k_b_rad_s,
                                 pusher.c_t_n_per_rad_s2, pusher.k_m_rad_s, pusher.k_b_rad_s])
        self.allocator_params_vector = self.allocator.packed_params
        self.invalid_steps = 0
        self._warned = False
        self.failsafe = FailsafeMonitor(params.failsafe, self.dt_s)
        #: ground contact (the land detector's first stage; the commander confirms it)
        self.land_detector = GroundContact(params.land_detector, self.dt_s,
                                           vehicle.mass_kg * G0_M_S2)
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self, vtol: VtolState = VtolState.MC, yaw_rad: float = 0.0,
              landed: bool = True, trim_inputs: F64 | None = None,
              pos_ned_m: F64 | None = None, vel_ned_m_s: F64 | None = None) -> None:
        """Start afresh in flight mode ``vtol``. A start in flight (the simulation's) gives
        ``trim_inputs`` (8,), the plant inputs the vehicle is trimmed at, so that the
        allocator's rate limits start from them and not from zero, and the position and
        velocity the estimator starts from (NED, from home)."""
        if self.estimator is not None:
            self.estimator.reset(pos_ned_m=pos_ned_m, vel_ned_m_s=vel_ned_m_s)
        if self.ideal is not None:
            self.ideal.reset()
        self.guidance.reset(yaw_rad=yaw_rad, vtol=vtol)
        self.failsafe.reset()
        if self.allocator.failed_rotors:
            self.allocator.set_failed_rotors(())
        self.allocator.reset()
        self.attitude.reset(np.zeros(3), np.zeros(3))
        self.land_detector.reset(landed)
        self._battery_remaining: float | None = None
        self.armed = False
        self.time_s = 0.0
        self.saturated = False
        self.last_inputs = ActuatorInputs.zeros()
        self.last_setpoint: Setpoint | None = None
        #: the last tick's sensor frame and navigation command (None: none / disarmed)
        self.last_frame: SensorFrame | None = None
        self.last_command: NavCommand | None = None
        self.last_estimate: StateEstimate | None = None
        self.last_moment = np.zeros(3)
        self.last_u = np.zeros(7)
        self.q_bar_pa = 0.0
        self._shortfall[:] = 0.0
        self._controller_reset_pending = True
        if trim_inputs is not None:
            trim = np.asarray(trim_inputs, dtype=np.float64)
            motor = self.vehicle.propulsion.lift_motor
            u0 = np.zeros(7)
            u0[0:3] = trim[5:8]
            u0[3:7] = [throttle_to_thrust(float(t), motor) for t in trim[0:4]]
            self.allocator.reset(u0)
            self.last_inputs = ActuatorInputs(trim.copy())

    # ------------------------------------------------------------------ the loop
    def estimate(self, frame: SensorFrame | None, truth: GroundTruth | None) -> StateEstimate:
        if self.ideal is not None:
            if truth is None:
                raise ValueError("the ideal estimator needs ground truth")
            return self.ideal.update_truth(truth)
        assert self.estimator is not None
        if frame is None:
            raise ValueError("the sensor estimator needs a sensor frame")
        return self.estimator.update(frame)

    def step(self, time_us: int, frame: SensorFrame | None,
             truth: GroundTruth | None = None, *,
             battery_remaining: float | None = None) -> ActuatorInputs:
        """One control tick at sim time ``time_us``; returns the physical plant inputs.
        ``battery_remaining``: the pack's remaining fraction 0..1 as last reported (None:
        unknown), for the commander's battery failsafe."""
        self.time_s = time_us * 1e-6
        self.last_frame = frame
        self._battery_remaining = battery_remaining
        try:
            est = self.estimate(frame, truth)
            self.last_estimate = est
            inputs = self._control(est)
        except (AttitudeInputError, ValueError) as exc:
            return self._hold(f"{type(exc).__name__}: {exc}")
        if not all_finite(inputs.values):
            return self._hold("non-finite command")
        self.last_inputs = inputs
        return inputs

    def estimate_valid(self, est: StateEstimate | None) -> bool:
        """Whether ``est`` may be armed on (the commander's pre-arm check): the ideal
        estimator always, the sensor estimator once attitude, heading and position are
        aligned."""
        if est is None:
            return False
        if self.params.estimator == "ideal":
            return True
        return bool(est.attitude_aligned and est.heading_aligned and est.position_valid)

    def _hold(self, why: str) -> ActuatorInputs:
        self.invalid_steps += 1
        if not self._warned:
            log.warning("autopilot: holding the last valid command (%s); further events are "
                        "only counted", why)
            self._warned = True
        return self.last_inputs

    def _control(self, est: StateEstimate) -> ActuatorInputs:
        vtol = self.guidance.state
        landed = self.land_detector.landed  # as of the last tick, until its update below
        cmd = self.commander.step(CommanderInputs(
            t_s=self.time_s, pos_ned_m=est.pos_ned_m, vel_ned_m_s=est.vel_ned_m_s,
            vtol_state=vtol, landed=landed, heading_rad=float(est.euler_rad[2]),
            estimator_valid=self.estimate_valid(est),
            battery_remaining=self._battery_remaining))
        self.last_command = cmd
        if cmd is None:
            self.armed = False
            self._controller_reset_pending = True
            self.allocator.reset()
            return ActuatorInputs.zeros()
        self.armed = True
        n_events = len(self.failsafe.events)
        cmd = self.failsafe.step(self.time_s, est, self.last_frame, cmd, vtol, landed,
                                 self.last_inputs, self.estimator is not None)
        if len(self.failsafe.events) != n_events:
            self._on_failsafe(self.failsafe.events[n_events:])
        sp = self.guidance.step(est.pos_ned_m, est.vel_ned_m_s, est.euler_rad, est.airspeed_m_s,
                                cmd, on_ground=landed)
        self.last_setpoint = sp
        landed = self.land_detector.update(-float(est.pos_ned_m[2]), float(est.vel_ned_m_s[2]),
                                           sp.thrust_rw_n, sp.vtol_state)
        if landed or self._controller_reset_pending:
            # on the ground the contact holds the attitude: keep the attitude law (and its
            # integrals and observers) from winding up against it
            self.attitude.reset(est.euler_rad, est.omega_frd_rad_s)
            self._controller_reset_pending = landed
        _, _, rho = isa(est.alt_msl_m, self.sim.isa_temperature_offset_k)
        self.q_bar_pa = aero_moment_estimate(est.vel_ned_m_s, est.q_wxyz, est.omega_frd_rad_s,
                                             rho, self._p_model, self._calm, self._zero3,
                                             self._force, self._m_aero, self._aero_out)
        moment = self.attitude.step(AttitudeInput(
            theta_rad=est.euler_rad, omega_frd_rad_s=est.omega_frd_rad_s,
            theta_d_rad=sp.theta_d_rad, dt_s=self.dt_s, moment_aero_hat_frd_n_m=self._m_aero,
            saturated=self.saturated, moment_shortfall_frd_n_m=self._shortfall,
        ))
        self.last_moment = moment
        v = self._v_c
        v[0:3] = moment
        v[3] = sp.thrust_rw_n
        u = self.allocator.solve(v, self.q_bar_pa, sp.alloc_mode)
        self.last_u = u
        self.saturated = bool(self.allocator.saturated)
        # what the allocator achieved (B u) against what was asked: the observers integrate
        # the applied input, so a saturated surface is not mistaken for a disturbance
        out = np.empty(8)
        if not allocation_outputs(self.allocator_params_vector, self.q_bar_pa, u, moment,
                                  float(sp.thrust_fw_n), sp.alloc_mode is not AllocationMode.RW,
                                  self._motors, self._B, self._shortfall, out):
            # a non-finite thrust: the allocator's own conversions raise the ValueError
            out[0:4] = self.allocator.lift_throttles(u)
            out[4] = self.allocator.pusher_throttle(sp.thrust_fw_n, sp.alloc_mode)
            out[5:8] = u[0:3]
        return ActuatorInputs(out)

    def _on_failsafe(self, events: list[FailsafeEvent]) -> None:
        """React to failsafes that just fired: a lift-motor loss that lands takes that rotor
        out of the allocation (the other three then hold roll and pitch as well as they can,
        rather than the allocator asking the dead rotor for ever more; in the emergency
        transition only with ``motor_reallocate_in_transition``, see
        :class:`~hitl_bridge.autopilot.commander.failsafe.FailsafeParams`); the commander shows the
        failsafe's mode (HEARTBEAT custom_mode) and announces it (STATUSTEXT)."""
        fs = self.failsafe
        failed = fs.failed_motor
        reallocate = (Failsafe.MOTOR_LAND in fs.active
                      or fs.p.motor_reallocate_in_transition)
        if failed is not None and reallocate and failed not in self.allocator.failed_rotors:
            self.allocator.set_failed_rotors(self.allocator.failed_rotors | {failed})
        announce = getattr(self.commander, "announce_failsafe", None)
        for e in events:
            if announce is None:
                continue
            mode = e.get("mode")
            announce(f"Failsafe: {e['failsafe']}",
                     None if mode is None else FlightMode[mode])

    def controls(self) -> F64:
        """The last command as HIL_ACTUATOR_CONTROLS.controls (16,), PX4 channel order."""
        return self.channel_map.encode_actuators(self.last_inputs)

    @property
    def landed(self) -> bool:
        """On the ground, as the land detector's ground-contact stage sees it."""
        return self.land_detector.landed

    @property
    def vtol_state(self) -> VtolState:
        return self.guidance.state

    @property
    def alloc_mode(self) -> AllocationMode | None:
        return None if self.last_setpoint is None else self.last_setpoint.alloc_mode
