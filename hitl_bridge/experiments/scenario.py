"""Scenario files (``kind: scenario``): everything one run needs, validated before it starts.

A scenario names the vehicle, environment and autopilot configs, the attitude controller, the
initial state and flight mode, the reference program, which of the paper's disturbances are on,
whether the estimator sees noisy sensors or ground truth, the duration, the seed and the link.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from hitl_bridge.autopilot.commander.mission import PaperMissionParams
from hitl_bridge.core import config, paths
from hitl_bridge.core.config import ConfigError, Invalid, num, register_kind
from hitl_bridge.core.paths import controller_config, resolve_config
from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.sim.faults import FaultSpec

if TYPE_CHECKING:
    from hitl_bridge.autopilot.attitude.controller import ControllerConfig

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
    #: what the attitude controllers track (their gains' ``reference:``; None keeps the
    #: controller file's): "step", the paper's e1 = Theta - Theta_d with Theta_d as
    #: commanded (the tracking differentiator supplies Theta_d-dot and Theta_d-ddot only,
    #: paper Remark 3); "shaped", e1 against the differentiator's smoothed Theta_d
    definition: Literal["step", "shaped"] | None = None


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
    vehicle: str = paths.DEFAULT_VEHICLE
    sim: str = paths.DEFAULT_SIM
    autopilot: str = paths.DEFAULT_AUTOPILOT
    controller: str = "fxtdo-fxtismc"
    #: the vehicle's ``model:`` for this run (None: the vehicle file's): "paper" for the
    #: paper's experiments, "extended" for everything the plant models
    #: (hitl_bridge.core.params.PAPER_MODEL_OMITS lists the difference)
    model: Literal["paper", "extended"] | None = None
    estimator: Literal["sensors", "ideal"] = "ideal"
    #: bounded by the memory its log takes (:func:`log_memory_error`), not by a constant
    duration_s: float = num(gt=0)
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

    def config_references(self) -> list[config.Reference]:
        """The vehicle, sim, autopilot and controller files (and, through the autopilot's,
        the output map): checked by :func:`scenario_errors` and ``check-config``."""
        from hitl_bridge.autopilot.attitude.controller import ControllerConfig, known_controllers
        from hitl_bridge.autopilot.autopilot import AutopilotParams
        from hitl_bridge.core.params import SimParams, VehicleParams

        names = ", ".join(sorted(known_controllers()))
        return [config.Reference("vehicle", resolve_config(self.vehicle), VehicleParams),
                config.Reference("sim", resolve_config(self.sim), SimParams),
                config.Reference("autopilot", resolve_config(self.autopilot), AutopilotParams),
                config.Reference("controller", controller_config(self.controller),
                                 ControllerConfig,
                                 f"one of {names} or the path of a controller YAML",
                                 given=self.controller)]


def load_scenario(path: str | Path, *, controller: str | None = None, seed: int | None = None,
                  duration_s: float | None = None) -> Scenario:
    """Load and check a scenario (and what it references) before anything runs.

    Overrides from the command line are checked by the same rules as the file's values; their
    errors name the flag (``--seed``, ``--duration``, ``--controller``) instead of the key.
    Raises :class:`ConfigError` (one line) for every mistake.
    """
    sc = config.load(resolve_config(path), Scenario)
    file = str(path)
    if controller is not None:
        sc = replace(sc, controller=controller)
    if seed is not None:
        sc = replace(sc, seed=config.check_value(Scenario, "seed", seed, file, "--seed"))
    if duration_s is not None:
        sc = replace(sc, duration_s=config.check_value(Scenario, "duration_s", duration_s,
                                                       file, "--duration"))
    flags = {"controller": "--controller" if controller is not None else "controller",
             "duration_s": "--duration" if duration_s is not None else "duration_s"}
    check_scenario(sc, file, keys=flags)
    return sc


def check_scenario(sc: Scenario, file: str, *, keys: dict[str, str] | None = None) -> None:
    """Raise the first of :func:`scenario_errors`."""
    errors = scenario_errors(sc, file, keys=keys)
    if errors:
        raise errors[0]


def scenario_errors(sc: Scenario, file: str, *, keys: dict[str, str] | None = None
                    ) -> list[ConfigError]:
    """Cross-file checks, every error (empty if none): the referenced configs exist and load
    (each error names the bad file and key, and this file's key that referenced it), the
    duration is a whole number of physics steps and its log fits in memory. ``keys`` renames
    a key in the errors (a command-line flag that overrode it)."""
    from hitl_bridge.core.params import SimParams, VehicleParams

    keys = keys or {}
    errors = config.check_references(sc, file)
    if any(e.via[:1] == (f"{file}: sim",) or (e.file == file and e.key == "sim")
           for e in errors):
        return errors  # no physics rate to check the duration against
    sim = config.load(resolve_config(sc.sim), SimParams)
    vehicle_ok = not any(e.via[:1] == (f"{file}: vehicle",)
                         or (e.file == file and e.key == "vehicle") for e in errors)
    if sc.faults and vehicle_ok:
        try:
            check_faults(sc.faults, config.load(resolve_config(sc.vehicle), VehicleParams),
                         file)
        except ConfigError as exc:
            errors.append(exc)
    key = keys.get("duration_s", "duration_s")
    steps = sc.duration_s * sim.physics_rate_hz
    if abs(steps - round(steps)) > 1e-6:
        errors.append(ConfigError(file, key, f"a multiple of the physics step "
                                  f"({1.0 / sim.physics_rate_hz:g} s)", sc.duration_s))
    memory = log_memory_error(sc.duration_s, sim.physics_rate_hz, file, key)
    if memory is not None:
        errors.append(memory)
    if sc.reference.definition is not None and not any(
            e.file == file and e.key == "controller" for e in errors):
        try:
            controller_for(sc, file)
        except ConfigError as exc:
            errors.append(exc)
        except Exception:  # noqa: BLE001 - a broken controller file is reported above
            pass
    ckey = keys.get("controller", "controller")
    return [ConfigError(e.file, ckey, e.expected, e.got, via=e.via)
            if e.file == file and e.key == "controller" else e for e in errors]


def controller_for(sc: Scenario, file: str | None = None) -> ControllerConfig:
    """The scenario's controller config with its ``reference.definition`` applied.

    A controller whose gains have no ``reference`` key (a user's own) gets Theta_d as
    commanded in :class:`~hitl_bridge.autopilot.attitude.controller.AttitudeInput`, which is
    the ``step`` definition already; ``shaped`` cannot be imposed on it: ConfigError naming
    ``file`` (default the scenario's name)."""
    from hitl_bridge.autopilot.attitude.controller import ControllerConfig

    path = controller_config(sc.controller)
    cfg = config.load(path, ControllerConfig)
    definition = sc.reference.definition
    if definition is None:
        return cfg
    if not any(f.name == "reference" for f in fields(cfg.gains)):
        if definition == "step":
            return cfg
        raise ConfigError(file or sc.name, "reference.definition", "step (or none) for a "
                          f"controller whose gains have no 'reference' key ({path})",
                          definition)
    return ControllerConfig(type=cfg.type, gains=replace(cfg.gains, reference=definition))


def available_memory_bytes() -> int | None:
    """Memory the kernel could give this process now (Linux MemAvailable), else physical
    memory, else None (unknown: nothing is refused)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _bytes_text(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if abs(n) < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    raise AssertionError("unreachable")


def log_memory_error(duration_s: float, physics_rate_hz: float, file: str,
                     key: str = "duration_s") -> ConfigError | None:
    """The run's log (:class:`hitl_bridge.experiments.runner.RunLog`) is allocated whole
    before the run, one row of float64 per physics tick: a duration whose log does not fit in
    the memory available now would fail at once (MemoryError) or get the process killed."""
    per_s = physics_rate_hz * len(COLUMNS) * 8
    need = duration_s * per_s
    avail = available_memory_bytes()
    if avail is None or need <= avail:
        return None
    return ConfigError(file, key, f"at most {math.floor(avail / per_s):d} s: the run's log "
                       f"is held in memory, {physics_rate_hz:g} Hz x {len(COLUMNS)} columns x "
                       f"8 B = {_bytes_text(per_s)} per simulated second, {_bytes_text(need)} "
                       f"for this run, {_bytes_text(avail)} available", duration_s)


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
