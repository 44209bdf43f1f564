"""What a ``reproduce`` run varies (issue 11): the reference definition the attitude
controllers track, the vehicle model, and the baselines' gains from a ``tune`` file.

* ``reference``: ``step`` (the paper's e1 = Theta - Theta_d with Theta_d as commanded; the
  tracking differentiator supplies Theta_d-dot and Theta_d-ddot only) or ``shaped`` (e1
  against the differentiator's smoothed Theta_d).
* ``model``: ``paper`` (the plant of the paper's equations) or ``extended``
  (:data:`hitl_bridge.core.params.PAPER_MODEL_OMITS` lists the difference).
* ``baselines``: ``fair`` or ``best`` gains of a ``hitl-bridge tune`` report
  (:mod:`hitl_bridge.experiments.tune`), written as controller files a run can fly.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from hitl_bridge.core.paths import CONFIG_DIR, controller_config

DEFAULT_TUNE_FILE = CONFIG_DIR.parent / "docs" / "tune.json"  # the shipped tune report
#: the tune file's gains for each table: its mode's, both modes' for the missions
TUNE_CHOICE = {2: "rw", 4: "rw", 3: "fw", 5: "fw", 6: "mission", 7: "mission"}


@dataclass(frozen=True)
class Variant:
    """What a reproduce run chose (issue 11): the reference definition and vehicle model
    (None: the scenarios' own, ``step`` and ``paper``), the baselines' gains (``fair`` or
    ``best``, from ``tune_file``; fair without a tune file: the shipped YAML files)."""

    reference: str | None = None
    model: str | None = None
    baselines: str = "fair"
    tune_file: str | None = None

    def label(self) -> str:
        return (f"reference {self.reference or 'step'}, model {self.model or 'paper'}, "
                f"baselines {self.baselines}")


def apply_variant(sc: Any, reference: str | None, model: str | None) -> Any:
    """A scenario with the reference definition and vehicle model replaced (None: kept)."""
    if reference is not None:
        sc = dataclasses.replace(sc, reference=dataclasses.replace(sc.reference,
                                                                   definition=reference))
    if model is not None:
        sc = dataclasses.replace(sc, model=model)
    return sc


def controller_gains(controller: str, point: dict[str, float], definition: str) -> Any:
    """The controller's gains dataclass: its shipped YAML with the grid point applied."""
    from hitl_bridge.autopilot.attitude.controller import ControllerConfig
    from hitl_bridge.core import config

    g = config.load(controller_config(controller), ControllerConfig).gains
    if controller == "ndi":
        g = dataclasses.replace(g, omega_n_rad_s=point["omega_n_rad_s"], zeta=point["zeta"])
    elif controller == "ftdo-ntsmc":
        g = dataclasses.replace(g, k_s=point["k"], k_p=point["k"], beta=point["beta"],
                                observer=dataclasses.replace(g.observer,
                                                             lipschitz=point["lipschitz"]))
    elif controller == "fxtdo-fxtismc":
        c = g.controller
        g = dataclasses.replace(g, controller=dataclasses.replace(
            c, k1=c.k1 * point["k_scale"], k2=c.k2 * point["k_scale"], mu=point["mu"]))
    else:
        raise ValueError(f"no grid for controller {controller!r}")
    return dataclasses.replace(g, reference=definition)


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    return obj


def write_controller_yaml(controller: str, point: dict[str, float], definition: str,
                          path: Path, comment: str = "") -> Path:
    """A ``kind: controller`` file with the grid point's gains (loadable by ``fly``)."""
    from hitl_bridge.autopilot.attitude.controller import known_controllers

    gains = controller_gains(controller, point, definition)
    assert controller in known_controllers()
    body = {"kind": "controller", "type": controller, "gains": _plain(gains)}
    path.parent.mkdir(parents=True, exist_ok=True)
    head = f"# {comment}\n" if comment else ""
    path.write_text(head + yaml.safe_dump(body, sort_keys=False))
    return path


def load_choice(tune_file: str | Path, definition: str, controller: str, which: str,
                dest_dir: Path) -> Path:
    """The controller YAML ``tune`` chose, written into ``dest_dir``: ``which`` is ``fair`` or
    ``best_rw`` / ``best_fw`` / ``best_mission``. Raises ValueError (one line) if the tune
    file lacks it."""
    path = Path(tune_file)
    try:
        report = json.loads(path.read_text())
        ch = report["definitions"][definition]["controllers"][controller]
        entry = ch["fair"] if which == "fair" else ch["best"][which.removeprefix("best_")]
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: no {which} gains of {controller} for the {definition} "
                         f"reference ({type(exc).__name__}: {exc}); run hitl-bridge tune"
                         ) from None
    return write_controller_yaml(controller, entry["point"], definition,
                                 dest_dir / f"{controller}_{which}.yaml",
                                 f"from {path}: {which} ({entry['note']})").resolve()
