"""Figures comparing the three controllers (the paper's Figures 3-5), from run directories.

* :func:`step_figure` — reference and actual roll, pitch and yaw of the three controllers of
  one step scenario (a panel per axis), the paper's Figures 3-4;
* :func:`mission_figure` — the full mission of the three controllers in the layout of the
  paper's Figure 5: 3-D trajectory, altitude, airspeed, attitude tracking (roll, pitch, yaw)
  and actuator commands (sum of the lift-rotor thrusts, aileron, pusher thrust), the flight
  modes of the proposed controller's run shaded (RW green, transition purple, FW grey).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from hitl_bridge.experiments.figures import shade_modes  # noqa: E402
from hitl_bridge.experiments.paper_tables import CONTROLLER_LABELS  # noqa: E402
from hitl_bridge.experiments.runfiles import read_csv  # noqa: E402

F64 = NDArray[np.float64]
COLORS = {"ndi": "#1f77b4", "ftdo-ntsmc": "#ff7f0e", "fxtdo-fxtismc": "#d62728"}
PROPOSED = "fxtdo-fxtismc"


def _load(run_dirs: dict[str, Path]) -> dict[str, dict[str, F64]]:
    return {c: read_csv(p / "log.csv") for c, p in run_dirs.items()}


def _refs(ax: Axes, logs: dict[str, dict[str, F64]], col: str) -> None:
    """One black dashed reference if the controllers share it, else one per controller
    (the FW yaw reference comes from each run's own coordinated turn)."""
    refs = [d[col] for d in logs.values()]
    same = all(r.shape == refs[0].shape and np.allclose(r, refs[0], equal_nan=True, atol=1e-6)
               for r in refs)
    if same:
        d0 = next(iter(logs.values()))
        ax.plot(d0["t_s"], refs[0], "k--", lw=1.0, label="reference")
        return
    for c, d in logs.items():
        ax.plot(d["t_s"], d[col], ":", color=COLORS.get(c, "k"), lw=1.0,
                label=f"reference ({CONTROLLER_LABELS.get(c, c)})")


def step_figure(run_dirs: dict[str, Path], path: Path, title: str) -> Path:
    """Reference vs actual attitude (deg) of the controllers in ``run_dirs`` (controller ->
    run directory), one panel per axis; returns ``path``."""
    logs = _load(run_dirs)
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, name, letter in zip(axes, ("roll", "pitch", "yaw"), "abc", strict=True):
        _refs(ax, logs, f"{name}_ref_deg")
        for c, d in logs.items():
            ax.plot(d["t_s"], d[f"{name}_deg"], color=COLORS.get(c), lw=1.1,
                    label=CONTROLLER_LABELS.get(c, c))
        ax.set_ylabel(f"({letter}) {name} (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mission_figure(run_dirs: dict[str, Path], path: Path, title: str) -> Path:
    """The full mission of the controllers in ``run_dirs`` (paper's Figure 5 layout)."""
    logs = _load(run_dirs)
    shade = logs.get(PROPOSED) or next(iter(logs.values()))
    fig = plt.figure(figsize=(15, 11))
    ax3 = fig.add_subplot(3, 3, 1, projection="3d")
    for c, d in logs.items():
        ax3.plot(d["east_m"], d["north_m"], d["altitude_m"], color=COLORS.get(c), lw=1.0,
                 label=CONTROLLER_LABELS.get(c, c))
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("altitude (m)")
    ax3.set_title("(a) trajectory")
    ax3.legend(fontsize=7)
    panels: list[tuple[str, str, str, str | None]] = [
        ("(b) altitude", "altitude_m", "m", None),
        ("(c) airspeed", "airspeed_m_s", "m/s", None),
        ("(d) roll", "roll_deg", "deg", "roll_ref_deg"),
        ("(e) pitch", "pitch_deg", "deg", "pitch_ref_deg"),
        ("(f) yaw", "yaw_deg", "deg", "yaw_ref_deg"),
        ("(g) lift-rotor thrust T1+T2+T3+T4", "lift_thrust_n", "N", None),
        ("(h) aileron", "aileron_deg", "deg", None),
        ("(i) pusher thrust T5", "thrust_pusher_n", "N", None),
    ]
    for d in logs.values():
        d["lift_thrust_n"] = np.sum([d[f"thrust_{i}_n"] for i in range(1, 5)], axis=0)
    for k, (name, col, unit, ref) in enumerate(panels, start=2):
        ax = fig.add_subplot(3, 3, k)
        shade_modes(ax, shade["t_s"], shade["vtol_state"])
        if ref is not None:
            _refs(ax, logs, ref)
        for c, d in logs.items():
            ax.plot(d["t_s"], d[col], color=COLORS.get(c), lw=0.8,
                    label=CONTROLLER_LABELS.get(c, c))
        ax.set_title(name)
        ax.set_ylabel(unit)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        if k == 5:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title + f"  (modes of {CONTROLLER_LABELS[PROPOSED]}'s run: green RW, "
                 "purple transition, grey FW)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
