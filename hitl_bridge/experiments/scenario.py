"""Scenario files (``kind: scenario``): everything one run needs, validated before it starts.

A scenario names the vehicle, environment and autopilot configs, the attitude controller, the
initial state and flight mode, the reference program, which of the paper's disturbances are on,
whether the estimator sees noisy sensors or ground truth, the duration, the seed and the link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from hitl_bridge import config
from hitl_bridge.config import ConfigError, Invalid, num, register_kind
from hitl_bridge.control.mission import PaperMissionParams
from hitl_bridge.paths import controller_config, resolve_config
from hitl_bridge.sim.faults import FaultSpec

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class InitialState:
    #: "ground": at rest on the ground at home; "rw_hover": hovering at trim; "fw_cruise":
    #: level cruise trim at ``airspeed_m_s``
    mode: Literal["ground", "rw_hover", "fw_cruise"] = "ground"
    altitude_m: float = num(150.0, ge=0, le=5000)
    airspeed_m_s: float = num(21.0, gt=0, le=60)
    heading_deg: float = num(0.0, ge=-180, le=360)


@dataclass(frozen=True, kw_only=True)
class AttitudeStep:
    """Θ_d = before for t < t_step, after from t_step (deg, relative to the trim attitude);
    in FW the yaw reference comes from the coordinated turn (paper Section 4.1)."""

    t_step_s: float = num(2.0, ge=0)
    before_deg: Vec3 = (0.0, 0.0, 0.0)
    after_deg: Vec3 = (3.0, 3.0, 3.0)

    def validate(self) -> None:
        for name in ("before_deg", "after_deg"):
            for i, v in enumerate(getattr(self, name)):
                if abs(v) > (80.0 if i == 1 else 180.0):
                    raise Invalid(f"{name}[{i}]", "an attitude the vehicle can fly (|pitch| <= "
                                  "80 deg, |roll|, |yaw| <= 180 deg)", v)


@dataclass(frozen=True, kw_only=True)
class Reference:
    type: Literal["attitude_step", "paper_mission", "ground_station"]
    step: AttitudeStep = field(default_factory=AttitudeStep)
    mission: PaperMissionParams = field(default_factory=PaperMissionParams)


@dataclass(frozen=True, kw_only=True)
class Disturbances:
    """Switches for the paper's disturbances; their parameters are the sim config's."""

    disturbance_moment: bool = False
    coefficient_uncertainty: bool = False
    dryden: bool = False
    gust: bool = False


@dataclass(frozen=True, kw_only=True)
class Link:
    #: inprocess: bridge and autopilot in one process over memory:// (deterministic);
    #: tcp: two processes over real TCP on loopback (hitl-bridge sitl + hitl-bridge autopilot)
    mode: Literal["inprocess", "tcp"] = "inprocess"
    #: pace the simulation at wall-clock rate (HITL-like) instead of as fast as possible
    realtime: bool = False


@register_kind("scenario")
@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    description: str = ""
    vehicle: str = "configs/vehicles/dual_system_hybrid.yaml"
    sim: str = "configs/sim/default.yaml"
    autopilot: str = "configs/autopilot/default.yaml"
    controller: str = "fxtdo-fxtismc"
    estimator: Literal["sensors", "ideal"] = "ideal"
    duration_s: float = num(gt=0, le=36000)
    seed: int = num(0, ge=0)
    initial: InitialState = field(default_factory=InitialState)
    reference: Reference
    disturbances: Disturbances = field(default_factory=Disturbances)
    link: Link = field(default_factory=Link)
    #: plant faults on a time schedule (hitl_bridge.sim.faults: target, type, start_s, end_s
    #: and the type's parameters)
    faults: tuple[FaultSpec, ...] = ()
    #: the physics rate must divide into this duration; checked against the sim config
    #: when the run is built (see check_scenario)

    def validate(self) -> None:
        if self.reference.type == "attitude_step":
            if self.reference.step.t_step_s >= self.duration_s:
                raise Invalid("reference.step.t_step_s", "a step time before the end of the "
                              f"run ({self.duration_s:g} s)", self.reference.step.t_step_s)
            if self.initial.mode == "ground":
                raise Invalid("initial.mode", "rw_hover or fw_cruise for an attitude step "
                              "(the vehicle must be flying)", self.initial.mode)


def load_scenario(path: str | Path, *, controller: str | None = None, seed: int | None = None,
                  duration_s: float | None = None) -> Scenario:
    """Load and check a scenario (and what it references) before anything runs.

    Overrides from the command line are applied and checked the same way. Raises
    :class:`ConfigError` (one line) for every mistake.
    """
    sc = config.load(resolve_config(path), Scenario)
    file = str(path)
    if controller is not None:
        sc = replace(sc, controller=controller)
    if seed is not None:
        if seed < 0:
            raise ConfigError(file, "seed", "an integer >= 0", seed)
        sc = replace(sc, seed=seed)
    if duration_s is not None:
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(file, "duration_s", "a number > 0", duration_s)
        sc = replace(sc, duration_s=duration_s)
    check_scenario(sc, file)
    return sc


def check_scenario(sc: Scenario, file: str) -> None:
    """Cross-file checks: referenced configs exist and load, the controller exists, the
    duration is a whole number of physics steps."""
    from hitl_bridge.control.attitude import ControllerConfig
    from hitl_bridge.control.autopilot import AutopilotParams
    from hitl_bridge.sim.params import SimParams, VehicleParams

    for key, cls in (("vehicle", VehicleParams), ("sim", SimParams),
                     ("autopilot", AutopilotParams)):
        path = resolve_config(getattr(sc, key))
        if not path.exists():
            raise ConfigError(file, key, "the path of an existing config file", str(path))
        config.load(path, cls)
    cpath = controller_config(sc.controller)
    if not cpath.exists():
        from hitl_bridge.control.attitude import known_controllers

        names = sorted(k for k in known_controllers())
        raise ConfigError(file, "controller", "one of " + ", ".join(names) +
                          " or the path of a controller YAML", sc.controller)
    config.load(cpath, ControllerConfig)
    sim = config.load(resolve_config(sc.sim), SimParams)
    if sc.faults:
        check_faults(sc.faults, config.load(resolve_config(sc.vehicle), VehicleParams), file)
    steps = sc.duration_s * sim.physics_rate_hz
    if abs(steps - round(steps)) > 1e-6:
        raise ConfigError(file, "duration_s", f"a multiple of the physics step "
                          f"({1.0 / sim.physics_rate_hz:g} s)", sc.duration_s)


def check_faults(faults: tuple[FaultSpec, ...], vehicle: object, file: str,
                 key: str = "faults") -> None:
    """Faults against the vehicle: a stuck deflection within the servo limit, cells to lose."""
    from hitl_bridge.sim.faults import FaultType

    surfaces = vehicle.surfaces  # type: ignore[attr-defined]
    cells = vehicle.battery.cells  # type: ignore[attr-defined]
    for i, f in enumerate(faults):
        max_deg = (getattr(surfaces, f.target.value).max_deflection_deg
                   if f.type == FaultType.STUCK else None)
        if max_deg is not None and f.deflection_deg is not None \
                and abs(f.deflection_deg) > max_deg:
            raise ConfigError(file, f"{key}[{i}].deflection_deg",
                              f"a deflection within the servo limit (+-{max_deg:g} deg)",
                              f.deflection_deg)
        if f.type == FaultType.CELL_FAILURE and (f.cells_lost or 1) >= cells:
            raise ConfigError(file, f"{key}[{i}].cells_lost",
                              f"fewer than the pack's {cells} cells", f.cells_lost)
