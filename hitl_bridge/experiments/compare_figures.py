"""Figures comparing the three controllers (the paper's Figures 3-5), from run directories.

* :func:`paper_step_figure` — the paper's Figures 3 (clean) and 4 (disturbed) as it draws
  them: RW roll, pitch, yaw in (a)-(c), FW in (d)-(f);
* :func:`paper_mission_figure` — the paper's Figure 5 with its panels (per-rotor thrust
  commands, every surface command, the pusher's thrust command);
* :func:`step_figure` — reference and actual roll, pitch and yaw of the three controllers of
  one step scenario (a panel per axis), the paper's Figures 3-4;
* :func:`mission_figure` — the full mission of the three controllers in the layout of the
  paper's Figure 5: 3-D trajectory, altitude, airspeed, attitude tracking (roll, pitch, yaw)
  and actuator commands (sum of the lift-rotor thrusts, aileron, pusher thrust), the flight
  modes of the proposed controller's run shaded (RW green, transition purple, FW grey).

Time series longer than a panel has pixel columns are drawn through M4 (as the run figures
are, :func:`~hitl_bridge.experiments.figures.m4_indices`): a 300 s mission's 75,000 samples
per line become a few thousand spanning the same pixels in each column. Each figure passes
its panels' width in pixels (an upper bound: figure width x dpi / columns).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from hitl_bridge.experiments.figures import series, shade_modes  # noqa: E402
from hitl_bridge.experiments.paper_tables import CONTROLLER_LABELS  # noqa: E402
from hitl_bridge.experiments.runfiles import read_csv  # noqa: E402

F64 = NDArray[np.float64]
COLORS = {"ndi": "#1f77b4", "ftdo-ntsmc": "#ff7f0e", "fxtdo-fxtismc": "#d62728"}
PROPOSED = "fxtdo-fxtismc"
#: a panel's width in pixels in the 3x3 grid of Figure 5 (15 in at 100 dpi, 3 columns)
_GRID_PX = 500
#: Figure 5's panels (b)-(f): (title, column, unit, reference column or None)
_FIGURE5_PANELS: list[tuple[str, str, str, str | None]] = [
        ("(b) altitude", "altitude_m", "m", None),
        ("(c) airspeed", "airspeed_m_s", "m/s", None),
        ("(d) roll", "roll_deg", "deg", "roll_ref_deg"),
        ("(e) pitch", "pitch_deg", "deg", "pitch_ref_deg"),
        ("(f) yaw", "yaw_deg", "deg", "yaw_ref_deg"),
]


def _load(run_dirs: dict[str, Path]) -> dict[str, dict[str, F64]]:
    return {c: read_csv(p / "log.csv") for c, p in run_dirs.items()}


def _refs(ax: Axes, logs: dict[str, dict[str, F64]], col: str, px: int) -> None:
    """One black dashed reference if the controllers share it, else one per controller
    (the FW yaw reference comes from each run's own coordinated turn); ``px``: the panel's
    width in pixels (module doc)."""
    refs = [d[col] for d in logs.values()]
    same = all(r.shape == refs[0].shape and np.allclose(r, refs[0], equal_nan=True, atol=1e-6)
               for r in refs)
    if same:
        d0 = next(iter(logs.values()))
        ax.plot(*series(d0["t_s"], refs[0], px), "k--", lw=1.0, label="reference")
        return
    for c, d in logs.items():
        ax.plot(*series(d["t_s"], d[col], px), ":", color=COLORS.get(c, "k"), lw=1.0,
                label=f"reference ({CONTROLLER_LABELS.get(c, c)})")


def _controller_lines(ax: Axes, logs: dict[str, dict[str, F64]], col: str, lw: float,
                      px: int) -> None:
    """Column ``col`` against time, one line per controller in its colour and label
    (through M4 for a panel ``px`` pixels wide)."""
    for c, d in logs.items():
        ax.plot(*series(d["t_s"], d[col], px), color=COLORS.get(c), lw=lw,
                label=CONTROLLER_LABELS.get(c, c))


def _trajectory_panel(fig: Figure, logs: dict[str, dict[str, F64]]) -> None:
    """Figure 5's (a): the 3-D trajectory of each controller, first cell of the 3x3 grid."""
    ax3 = fig.add_subplot(3, 3, 1, projection="3d")
    for c, d in logs.items():
        ax3.plot(d["east_m"], d["north_m"], d["altitude_m"], color=COLORS.get(c), lw=1.0,
                 label=CONTROLLER_LABELS.get(c, c))
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("altitude (m)")
    ax3.set_title("(a) trajectory")
    ax3.legend(fontsize=7)


def _time_panels(fig: Figure, logs: dict[str, dict[str, F64]], shade: dict[str, F64],
                 panels: list[tuple[str, str, str, str | None]]) -> None:
    """Figure 5's time panels from the grid's second cell on: (title, column, unit,
    reference column or None) each, the flight modes of ``shade``'s run shaded, the legend
    in the fourth cell."""
    for k, (name, col, unit, ref) in enumerate(panels, start=2):
        ax = fig.add_subplot(3, 3, k)
        shade_modes(ax, shade["t_s"], shade["vtol_state"])
        if ref is not None:
            _refs(ax, logs, ref, _GRID_PX)
        _controller_lines(ax, logs, col, lw=0.8, px=_GRID_PX)
        ax.set_title(name)
        ax.set_ylabel(unit)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        if k == 5:
            ax.legend(fontsize=7, loc="best")


def step_figure(run_dirs: dict[str, Path], path: Path, title: str) -> Path:
    """Reference vs actual attitude (deg) of the controllers in ``run_dirs`` (controller ->
    run directory), one panel per axis; returns ``path``."""
    logs = _load(run_dirs)
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for ax, name, letter in zip(axes, ("roll", "pitch", "yaw"), "abc", strict=True):
        _refs(ax, logs, f"{name}_ref_deg", 880)  # 8 in at 110 dpi
        _controller_lines(ax, logs, f"{name}_deg", lw=1.1, px=880)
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
    _trajectory_panel(fig, logs)
    panels = [
        *_FIGURE5_PANELS,
        ("(g) lift-rotor thrust T1+T2+T3+T4", "lift_thrust_n", "N", None),
        ("(h) aileron", "aileron_deg", "deg", None),
        ("(i) pusher thrust T5", "thrust_pusher_n", "N", None),
    ]
    for d in logs.values():
        d["lift_thrust_n"] = np.sum([d[f"thrust_{i}_n"] for i in range(1, 5)], axis=0)
    _time_panels(fig, logs, shade, panels)
    fig.suptitle(title + f"  (modes of {CONTROLLER_LABELS[PROPOSED]}'s run: green RW, "
                 "purple transition, grey FW)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def paper_step_figure(rw_dirs: dict[str, Path], fw_dirs: dict[str, Path], path: Path,
                      title: str) -> Path:
    """The paper's Figures 3-4 as it draws them: (a)-(c) roll, pitch, yaw in RW, (d)-(f) in
    FW, reference and actual of the three controllers (one condition: clean for Figure 3,
    disturbed for Figure 4). A mode without runs is left empty."""
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    for row, (mode, dirs) in enumerate((("RW", rw_dirs), ("FW", fw_dirs))):
        logs = _load(dirs) if dirs else {}
        for col, name in enumerate(("roll", "pitch", "yaw")):
            ax = axes[row, col]
            letter = "abcdef"[3 * row + col]
            if logs:
                _refs(ax, logs, f"{name}_ref_deg", 470)  # 14 in at 100 dpi, 3 columns
                _controller_lines(ax, logs, f"{name}_deg", lw=1.1, px=470)
            ax.set_title(f"({letter}) {name} in {mode} mode", fontsize=10)
            ax.set_ylabel(f"{name} (deg)")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("time (s)")
    if rw_dirs or fw_dirs:
        axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _thrust_commands(run_dir: Path, d: dict[str, F64]) -> dict[str, F64]:
    """Thrust commands (N) of rotors 1-5 from the logged throttle commands through the run's
    own vehicle file (T = c_T (k_m delta + k_b)^2, eqs. 2-3)."""
    from hitl_bridge.core import config
    from hitl_bridge.core.params import VehicleParams

    v = config.load(run_dir / "config" / "vehicle.yaml", VehicleParams)
    out = {}
    for i, (col, m) in enumerate([(f"throttle_{k}", v.propulsion.lift_motor)
                                  for k in range(1, 5)]
                                 + [("throttle_pusher", v.propulsion.pusher_motor)], start=1):
        w = m.k_m_rad_s * d[col] + m.k_b_rad_s
        out[f"T{i}"] = m.c_t_n_per_rad_s2 * w * w
    return out


def paper_mission_figure(run_dirs: dict[str, Path], path: Path, title: str) -> Path:
    """The paper's Figure 5 with its panels: (a) trajectory, (b) altitude, (c) airspeed,
    (d)-(f) reference and actual roll, pitch, yaw of the three controllers, and the proposed
    controller's commands: (g) thrust commands of propellers 1-4, (h) the control-surface
    commands (aileron, right and left ruddervator), (i) the thrust command of propeller 5.
    Flight modes of its run shaded (RW green, transition purple, FW grey)."""
    logs = _load(run_dirs)
    own = PROPOSED if PROPOSED in logs else next(iter(logs))
    shade = logs[own]
    fig = plt.figure(figsize=(15, 11))
    _trajectory_panel(fig, logs)
    _time_panels(fig, logs, shade, _FIGURE5_PANELS)
    t = shade["t_s"]
    thrust = _thrust_commands(run_dirs[own], shade)
    label = CONTROLLER_LABELS.get(own, own)
    ax = fig.add_subplot(3, 3, 7)
    shade_modes(ax, t, shade["vtol_state"])
    for i in range(1, 5):
        ax.plot(*series(t, thrust[f"T{i}"], _GRID_PX), lw=0.7, label=f"T{i}")
    ax.set_title(f"(g) propeller 1-4 thrust commands ({label})")
    ax.set_ylabel("N")
    ax.legend(fontsize=7, ncol=2)
    ax = fig.add_subplot(3, 3, 8)
    shade_modes(ax, t, shade["vtol_state"])
    for col, name in (("aileron_deg", "aileron"), ("ruddervator_right_deg", "right ruddervator"),
                      ("ruddervator_left_deg", "left ruddervator")):
        ax.plot(*series(t, shade[col], _GRID_PX), lw=0.7, label=name)
    ax.set_title(f"(h) control-surface commands ({label})")
    ax.set_ylabel("deg")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(3, 3, 9)
    shade_modes(ax, t, shade["vtol_state"])
    ax.plot(*series(t, thrust["T5"], _GRID_PX), lw=0.7, color="k")
    ax.set_title(f"(i) propeller 5 thrust command ({label})")
    ax.set_ylabel("N")
    for ax in fig.axes[-3:]:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    fig.suptitle(title + "  (green RW, purple transition, grey FW)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
