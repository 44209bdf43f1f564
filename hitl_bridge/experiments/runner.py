"""Build a run from a scenario and fly it; log every control tick.

The loop is the paper's Figure 2 (STYLE rule 2)::

    frame = plant.sample_sensors()              # sensors at their own rates
    u = autopilot.step(t, frame, truth)         # estimator, modes, attitude law, allocation
    log.record(...)
    plant.step(u)

``run_direct`` calls the autopilot directly (no MAVLink: the controllers' own tests and the
codec-free benchmark); the ``fly`` command runs the same objects through the HIL link.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.autopilot import (
    AutopilotParams,
    AutopilotReset,
    Commander,
    MissionCommander,
    StandInAutopilot,
)
from hitl_bridge.autopilot.commander.inputs import CommanderInputs
from hitl_bridge.autopilot.commander.mission import MissionPhase, PaperMission
from hitl_bridge.autopilot.guidance import NavCommand, VtolState
from hitl_bridge.core import config
from hitl_bridge.core.measurements import ActuatorInputs, GroundTruth
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.paths import resolve_config
from hitl_bridge.core.rotations import quat_to_euler
from hitl_bridge.experiments.columns import COL, COLUMNS
from hitl_bridge.experiments.scenario import Scenario, controller_for
from hitl_bridge.model.layout import X_POS, X_Q, X_ROTOR, X_SURF, X_VEL
from hitl_bridge.sim.plant import Plant, PlantReset
from hitl_bridge.sim.trim import cruise_trim, hover_trim

F64 = NDArray[np.float64]

PHASES = list(MissionPhase)


@dataclass
class RunLog:
    """Preallocated control-rate log: ``data[k, COL[name]]``."""

    data: F64
    n: int = 0

    @classmethod
    def allocate(cls, n_ticks: int) -> RunLog:
        return cls(np.full((n_ticks, len(COLUMNS)), np.nan))

    def column(self, name: str) -> F64:
        return self.data[: self.n, COL[name]]

    def as_dict(self) -> dict[str, F64]:
        return {name: self.column(name) for name in COLUMNS}


class StepCommander:
    """The paper's attitude-step program about a trim attitude (Section 4.1)."""

    def __init__(self, sc: Scenario, trim_euler_rad: F64, pos_ned_m: F64, vtol: VtolState):
        self.step_cfg = sc.reference.step
        self.trim = trim_euler_rad.copy()
        self.cmd = NavCommand(pos_ned_m=pos_ned_m.copy(), vtol=vtol,
                              airspeed_m_s=sc.initial.airspeed_m_s,
                              yaw_rad=float(trim_euler_rad[2]))
        if vtol == VtolState.FW:
            psi = float(trim_euler_rad[2])
            self.cmd.pos_ned_m = pos_ned_m + np.array([1e6 * math.cos(psi),
                                                       1e6 * math.sin(psi), 0.0])
        self._before = self.trim + np.radians(self.step_cfg.before_deg)
        self._after = self.trim + np.radians(self.step_cfg.after_deg)
        self.cmd.attitude_rad = self._before.copy()

    def step(self, inputs: CommanderInputs) -> NavCommand | None:
        after = inputs.t_s >= self.step_cfg.t_step_s
        self.cmd.attitude_rad = self._after if after else self._before
        return self.cmd


@dataclass
class Run:
    scenario: Scenario
    vehicle: VehicleParams
    sim: SimParams
    autopilot_params: AutopilotParams
    plant: Plant
    autopilot: StandInAutopilot
    #: what the autopilot flies (None: a ground station's commander the run log ignores)
    commander: Commander | None
    trim_euler_rad: F64
    #: arguments of plant.reset / autopilot.reset that start the scenario (each link epoch)
    plant_reset: PlantReset
    autopilot_reset: AutopilotReset


def environment_for(sc: Scenario, sim: SimParams) -> SimParams:
    """The sim config with the scenario's disturbance switches applied."""
    w = sim.wind
    d = sc.disturbances
    wind = dataclasses.replace(
        w,
        disturbance_moment=dataclasses.replace(w.disturbance_moment,
                                               enabled=d.disturbance_moment),
        coefficient_uncertainty=dataclasses.replace(w.coefficient_uncertainty,
                                                    enabled=d.coefficient_uncertainty),
        dryden=dataclasses.replace(w.dryden, enabled=d.dryden),
        gust=dataclasses.replace(w.gust, enabled=d.gust),
    )
    return dataclasses.replace(sim, wind=wind)


def initial_state(sc: Scenario, plant: Plant) -> tuple[PlantReset, AutopilotReset, F64]:
    """Plant reset arguments, autopilot reset arguments and the trim attitude (rad) of the
    scenario's initial state."""
    init = sc.initial
    psi = math.radians(init.heading_deg)
    if init.mode == "ground":
        return ({"euler_rad": (0.0, 0.0, psi), "on_ground": True},
                {"vtol": VtolState.MC, "yaw_rad": psi, "landed": True},
                np.array([0.0, 0.0, psi]))
    if init.mode == "rw_hover":
        tp = hover_trim(plant.p, altitude_m=init.altitude_m)
        return ({"pos_ned_m": (0.0, 0.0, -init.altitude_m), "euler_rad": (0.0, 0.0, psi),
                 "rotor_rad_s": tp.x[X_ROTOR:X_ROTOR + 5]},
                {"vtol": VtolState.MC, "yaw_rad": psi, "landed": False,
                 "trim_inputs": tp.inputs,
                 "pos_ned_m": np.array([0.0, 0.0, -init.altitude_m])},
                np.array([0.0, 0.0, psi]))
    tp = cruise_trim(plant.p, init.airspeed_m_s, altitude_m=init.altitude_m)
    eul = quat_to_euler(tp.x[X_Q:X_Q + 4])
    eul[2] = psi
    return ({"pos_ned_m": (0.0, 0.0, -init.altitude_m), "euler_rad": eul,
             "vel_b_m_s": tp.x[X_VEL:X_VEL + 3], "rotor_rad_s": tp.x[X_ROTOR:X_ROTOR + 5],
             "surfaces_rad": tp.x[X_SURF:X_SURF + 3]},
            {"vtol": VtolState.FW, "yaw_rad": psi, "landed": False, "trim_inputs": tp.inputs,
             "pos_ned_m": np.array([0.0, 0.0, -init.altitude_m]),
             "vel_ned_m_s": init.airspeed_m_s * np.array([math.cos(psi), math.sin(psi), 0.0])},
            np.array([float(eul[0]), float(eul[1]), psi]))


def build(sc: Scenario, commander: Commander | None = None) -> Run:
    """Plant, autopilot and commander for a scenario, at its initial state."""
    vehicle = config.load(resolve_config(sc.vehicle), VehicleParams)
    if sc.model is not None:
        vehicle = dataclasses.replace(vehicle, model=sc.model)
    sim = environment_for(sc, config.load(resolve_config(sc.sim), SimParams))
    ap_params = dataclasses.replace(config.load(resolve_config(sc.autopilot), AutopilotParams),
                                    estimator=sc.estimator, mission=sc.reference.mission)
    plant = Plant(vehicle, sim, np.random.default_rng(sc.seed))
    plant_kw, ap_kw, trim_euler = initial_state(sc, plant)
    plant.schedule_faults(sc.faults)
    plant.reset(**plant_kw)
    if commander is None:
        if sc.reference.type == "paper_mission":
            commander = MissionCommander(PaperMission(sc.reference.mission))
        elif sc.reference.type == "attitude_step":
            commander = StepCommander(sc, trim_euler, plant.x[X_POS:X_POS + 3].copy(),
                                      ap_kw["vtol"])
        else:
            raise ValueError("the ground_station reference needs a ground-station commander")
    autopilot = StandInAutopilot(vehicle, sim, ap_params, controller_for(sc),
                                 commander=commander)
    autopilot.reset(**ap_kw)
    return Run(sc, vehicle, sim, ap_params, plant, autopilot, commander, trim_euler,
               plant_kw, ap_kw)


def record(log: RunLog, run: Run, truth: GroundTruth, u: ActuatorInputs) -> None:
    """Append one control tick (after the autopilot stepped, before the plant steps)."""
    ap = run.autopilot
    plant = run.plant
    row = log.data[log.n]
    log.n += 1
    row[0] = truth.time_us * 1e-6
    row[1:4] = np.degrees(quat_to_euler(truth.q_wxyz))
    sp = ap.last_setpoint
    row[4:7] = np.degrees(sp.theta_d_rad) if sp is not None else np.nan
    est = ap.last_estimate
    if est is not None:
        row[7:10] = np.degrees(est.euler_rad)
        row[20:23] = est.pos_ned_m
        row[24] = est.airspeed_m_s
    row[10:13] = np.degrees(truth.omega_frd_rad_s)
    row[13:16] = truth.pos_ned_m
    row[16] = -truth.pos_ned_m[2]
    row[17:20] = truth.vel_ned_m_s
    row[23] = truth.airspeed_m_s
    row[25] = math.degrees(truth.alpha_rad)
    row[26] = math.degrees(truth.beta_rad)
    row[27] = int(ap.vtol_state)
    mission = getattr(run.commander, "mission", None)
    row[28] = PHASES.index(mission.phase) if mission is not None else -1
    row[29] = float(ap.armed)
    row[30] = float(ap.landed)
    row[31] = float(truth.on_ground)
    row[32:37] = u.values[0:5]
    row[37:40] = np.degrees(u.values[5:8])
    row[40:43] = ap.last_moment
    if sp is not None:
        row[43] = sp.thrust_rw_n
        row[44] = sp.thrust_fw_n
    row[45] = float(ap.saturated)
    row[46] = ap.q_bar_pa
    row[47:52] = plant.thrusts_n
    row[52:55] = plant.wind_vector[0:3]
    battery = getattr(plant, "battery", None)
    if battery is not None:
        row[55] = battery.voltage_v
        row[56] = battery.current_a
        row[57] = battery.remaining


def run_direct(run: Run, duration_s: float | None = None,
               on_tick: Callable[[Run, GroundTruth, ActuatorInputs], None] | None = None,
               *, log: RunLog | None = None, stop: Callable[[], bool] | None = None,
               ) -> RunLog:
    """Fly the run with the autopilot called directly (no MAVLink); return the log (``log``,
    preallocated by the caller, or a new one). ``stop()``, checked after each plant step:
    when true the run ends there (the log's ``n`` says how far)."""
    sc = run.scenario
    duration = sc.duration_s if duration_s is None else duration_s
    n = int(round(duration * run.sim.physics_rate_hz))
    if log is None:
        log = RunLog.allocate(n)
    plant, ap = run.plant, run.autopilot
    for _ in range(n):
        frame = plant.sample_sensors()
        truth = plant.truth()
        u = ap.step(plant.time_us, frame, truth)
        record(log, run, truth, u)
        if on_tick is not None:
            on_tick(run, truth, u)
        plant.step(u)
        if stop is not None and stop():
            break
    return log
