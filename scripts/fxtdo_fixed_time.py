"""The FxTDO's fixed-time claim examined (issue 11): convergence time of the observer's error
system against the initial error, with the paper's gains and others that meet its theorem.

The error system is eq. 42, z1' = z2, z2' = g1(z) + g2(z) per axis (eqs. 14-15, 37), whatever
the disturbance (the observer cancels it exactly in continuous time). Theorems 1-2 ask for
k1, k2 > 0 (the polynomial k1 lambda + k2 Hurwitz) and upsilon in (0, 1); then the 0-limit
f0 is homogeneous of degree upsilon - 1 < 0 and the infinity-limit of degree 1 - upsilon > 0
(weights (2 - upsilon, 1)), and Andrieu et al.'s Lemma 10 gives fixed-time stability: a
settling time bounded over all initial errors, not one independent of them. The bound is
approached only as |z(0)|^-(1 - upsilon): with upsilon = 0.95 that is |z(0)|^-0.05, so over
any practical range the time keeps growing, about like log |z(0)|.

Each run integrates from z(0) = (e0, 0) (scipy's LSODA, tight tolerances) until |z1| and |z2|
are both below 1e-6 (rad, rad/s), and reports that time. Prints a Markdown table and writes
``--out`` (default docs/figures/fxtdo_fixed_time.png).

    python scripts/fxtdo_fixed_time.py [--out PNG] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

#: initial errors z1(0) (rad): 1e-2 .. 1e4
E0 = tuple(10.0 ** k for k in range(-2, 5))
TOL = 1e-6
#: (label, k1, k2, upsilon): Table 1's observer column, then gains that meet the same
#: conditions with a larger infinity-limit degree 1 - upsilon, and larger k1, k2
GAINS = (
    ("paper (Table 1): k1 10, k2 5, upsilon 0.95", 10.0, 5.0, 0.95),
    ("k1 10, k2 5, upsilon 0.8", 10.0, 5.0, 0.8),
    ("k1 10, k2 5, upsilon 0.5", 10.0, 5.0, 0.5),
    ("k1 40, k2 20, upsilon 0.5", 40.0, 20.0, 0.5),
)


def sig(x: float, a: float) -> float:
    return math.copysign(abs(x) ** a, x)


def convergence_time_s(e0: float, k1: float, k2: float, ups: float,
                       t_max_s: float = 200.0) -> float:
    """Time for the error system from (e0, 0) to enter |z1|, |z2| < TOL (inf if not by
    ``t_max_s``)."""
    g1e, g2e, x1e, x2e = ups / (2 - ups), ups, (2 - ups) / ups, 2 - ups

    def f(_t: float, z: np.ndarray) -> list[float]:
        z1, z2 = float(z[0]), float(z[1])
        return [z2, -k1 * (sig(z1, g1e) + sig(z1, x1e)) - k2 * (sig(z2, g2e) + sig(z2, x2e))]

    def inside(_t: float, z: np.ndarray) -> float:
        return max(abs(float(z[0])), abs(float(z[1]))) - TOL

    inside.terminal = True  # type: ignore[attr-defined]
    inside.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(f, (0.0, t_max_s), [e0, 0.0], method="LSODA", rtol=1e-10,
                    atol=1e-12, events=inside)
    if sol.t_events[0].size:
        return float(sol.t_events[0][0])
    return math.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/figures/fxtdo_fixed_time.png")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    res = {label: [convergence_time_s(e0, k1, k2, u) for e0 in E0]
           for label, k1, k2, u in GAINS}
    print("| gains | " + " | ".join(f"z1(0) = {e0:g}" for e0 in E0) + " |")
    print("|---|" + "---|" * len(E0))
    for label, ts in res.items():
        print(f"| {label} | " + " | ".join(f"{t:.2f} s" for t in ts) + " |")
    if args.json:
        Path(args.json).write_text(json.dumps({"e0": E0, "tol": TOL, "times_s": res},
                                              indent=1) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, ts in res.items():
        ax.semilogx(E0, ts, "o-", label=label)
    ax.set_xlabel("initial error z1(0) (rad), z2(0) = 0")
    ax.set_ylabel(f"time to |z| < {TOL:g} (s)")
    ax.set_title("FxTDO error system (eq. 42): convergence time vs initial error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
