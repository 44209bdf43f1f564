"""Figures of a run directory (matplotlib, PNG, no display needed).

``run_figures(run_dir)`` draws, from ``log.csv``:

* ``attitude.png`` — reference and actual roll, pitch and yaw;
* for a mission (the run left the ground) also ``mission.png`` in the layout of the paper's
  Figure 5: 3-D trajectory, altitude, airspeed, attitude tracking, lift-rotor thrusts, surface
  deflections and pusher thrust, with the flight modes shaded (RW green, transition purple, FW
  grey).

A time series longer than the figure has pixel columns is drawn through :func:`m4_indices`
(M4, Jugel et al., VLDB 2014: the first, last, smallest and largest sample of each of two
buckets per pixel column): in each pixel column the drawn line spans what the whole series
spans (within 2 px of 330 in 92 % of the columns of a 300 s random walk, at most 7 px:
tests/experiments/test_figures.py; antialiasing shades the once-drawn line less darkly than
the overdrawn one), and Agg and the legend's ``loc="best"`` (which tests every vertex against
every candidate box) get some 4,000 points instead of 75,000 for a 300 s run. It is a reshape
and two arg-reductions of numpy; a library for it (tsdownsample) would add a compiled
dependency for as many lines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from hitl_bridge.autopilot.guidance import VtolState  # noqa: E402
from hitl_bridge.experiments.metrics import segments  # noqa: E402

F64 = NDArray[np.float64]
MODE_COLORS = {
    int(VtolState.MC): ("#2ca02c", "RW"),
    int(VtolState.TRANSITION_FW): ("#9467bd", "transition"),
    int(VtolState.TRANSITION_MC): ("#9467bd", "transition"),
    int(VtolState.FW): ("#7f7f7f", "FW"),
}


def m4_indices(y: F64, buckets: int) -> NDArray[np.intp]:
    """The samples of ``y`` (n,) that M4 keeps with ``buckets`` equal buckets of consecutive
    samples (module doc), in order: each bucket's first, last, smallest and largest, and
    both samples at every start and end of a run of NaN (the line's gaps stay where they
    are). All of them when there are fewer than 4 per bucket."""
    n = y.size
    k = -(-n // max(buckets, 1))  # samples per bucket
    if k <= 4:
        return np.arange(n)
    m = n // k * k
    nan = np.isnan(y)
    low = np.where(nan, np.inf, y)[:m].reshape(-1, k)
    high = np.where(nan, -np.inf, y)[:m].reshape(-1, k)
    base = np.arange(0, m, k)
    keep = [base, base + k - 1, base + low.argmin(axis=1), base + high.argmax(axis=1),
            np.arange(m, n)]
    edges = np.flatnonzero(nan[1:] != nan[:-1])
    keep += [edges, edges + 1]
    return np.unique(np.concatenate(keep))


def series(t: F64, y: F64, px: int) -> tuple[F64, F64]:
    """``(t, y)`` through M4 for an axis about ``px`` pixel columns wide."""
    i = m4_indices(y, 2 * px)
    return t[i], y[i]


def _read(run_dir: Path) -> dict[str, F64]:
    from hitl_bridge.experiments.runlog_io import read_log

    return read_log(run_dir)  # log.parquet or log.csv


def shade_modes(ax: Any, t: F64, vtol: F64) -> None:
    """Shade the flight modes behind a time plot."""
    for value, (color, _label) in MODE_COLORS.items():
        for a, b in segments(vtol, float(value)):
            ax.axvspan(t[a], t[min(b, t.size - 1)], color=color, alpha=0.12, lw=0)


def attitude_figure(d: dict[str, F64], path: Path, title: str) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = d["t_s"]
    for ax, name in zip(axes, ("roll", "pitch", "yaw"), strict=True):
        shade_modes(ax, t, d["vtol_state"])
        ax.plot(*series(t, d[f"{name}_ref_deg"], 880), "k--", lw=1.0, label="reference")
        ax.plot(*series(t, d[f"{name}_deg"], 880), lw=1.2, label="actual")
        ax.set_ylabel(f"{name} (deg)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def mission_figure(d: dict[str, F64], path: Path, title: str) -> Path:
    t = d["t_s"]
    vtol = d["vtol_state"]
    fig = plt.figure(figsize=(14, 11))
    ax3 = fig.add_subplot(3, 3, 1, projection="3d")
    ax3.plot(d["east_m"], d["north_m"], d["altitude_m"], lw=1.0)
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("altitude (m)")
    ax3.set_title("(a) trajectory")
    Series = list[tuple[str, str, str | None]]
    panels: list[tuple[str, Series, str]] = [
        ("(b) altitude", [("altitude_m", "altitude", None)], "m"),
        ("(c) airspeed", [("airspeed_m_s", "airspeed", None)], "m/s"),
        ("(d) roll", [("roll_ref_deg", "reference", "k--"), ("roll_deg", "actual", None)],
         "deg"),
        ("(e) pitch", [("pitch_ref_deg", "reference", "k--"), ("pitch_deg", "actual", None)],
         "deg"),
        ("(f) yaw", [("yaw_ref_deg", "reference", "k--"), ("yaw_deg", "actual", None)], "deg"),
        ("(g) lift rotor thrusts", [(f"thrust_{i}_n", f"T{i}", None) for i in range(1, 5)],
         "N"),
        ("(h) control surfaces", [("aileron_deg", "aileron", None),
                                  ("ruddervator_right_deg", "right ruddervator", None),
                                  ("ruddervator_left_deg", "left ruddervator", None)], "deg"),
        ("(i) pusher thrust", [("thrust_pusher_n", "T5", None)], "N"),
    ]
    for k, (name, lines, unit) in enumerate(panels, start=2):
        ax = fig.add_subplot(3, 3, k)
        shade_modes(ax, t, vtol)
        for col, label, style in lines:
            tt, yy = series(t, d[col], 470)
            if style:
                ax.plot(tt, yy, style, lw=0.9, label=label)
            else:
                ax.plot(tt, yy, lw=0.9, label=label)
        ax.set_title(name)
        ax.set_ylabel(unit)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        if len(lines) > 1:
            ax.legend(fontsize=7, loc="best")
    fig.suptitle(title + "  (green: RW, purple: transition, grey: FW)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def run_figures(run_dir: str | Path, d: dict[str, F64] | None = None) -> list[Path]:
    """Draw the figures of one run directory (from ``d``, its log's columns, when the caller
    has read them already); returns their paths."""
    run_dir = Path(run_dir)
    if d is None:
        d = _read(run_dir)
    title = run_dir.name
    paths = [attitude_figure(d, run_dir / "attitude.png", title)]
    if float(np.nanmax(d["altitude_m"]) - np.nanmin(d["altitude_m"])) > 5.0:
        paths.append(mission_figure(d, run_dir / "mission.png", title))
    return paths


def campaign_figure(report: dict[str, Any], path: Path,
                    metrics: tuple[str, ...] = ("rmse_roll_deg", "rmse_pitch_deg",
                                                "rmse_yaw_deg")) -> Path | None:
    """``campaign.png``: per metric, each controller's values over the seeds as a box plot
    with every seed's value drawn on it (a campaign's :mod:`hitl_bridge.experiments.campaign`
    report). None if the runs have none of ``metrics``."""
    runs = report["runs"]
    names = [m for m in metrics if any(m in r["metrics"] for r in runs)]
    if not names:
        return None
    cs = report["controllers"]
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4.0), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        data = [[float(r["metrics"][name]) for r in runs
                 if r["controller"] == c and np.isfinite(r["metrics"].get(name, np.nan))]
                for c in cs]
        ax.boxplot(data, showfliers=False)
        ax.set_xticks(range(1, len(cs) + 1), cs, rotation=20)
        for i, vals in enumerate(data, start=1):
            ax.plot(np.full(len(vals), float(i)), vals, "o", ms=3, alpha=0.6)
        ax.set_title(name)
        ax.set_yscale("log" if all(v > 0 for vals in data for v in vals) and any(
            vals for vals in data) else "linear")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"{report['scenario']}: {len(report['seeds'])} seeds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
