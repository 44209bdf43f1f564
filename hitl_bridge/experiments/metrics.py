"""Performance indexes of the paper's Tables 2-7, defined once.

Signals are sampled uniformly at ``dt_s`` (the control rate); angles in degrees where the name
says so. Every function is a pure function of arrays, tested on signals with known answers.

* overshoot: the largest excursion beyond the new reference after a step, in % of the step.
* settling time: the time after the step from which the response stays within ``band`` (2 %
  of the step by default, MODEL.md's choice) of the reference, in seconds.
* RMSE: sqrt(mean(e^2)); ISE: sum(e^2) dt (rectangle rule, so that ISE = RMSE^2 * duration
  exactly, the relation the paper's tables obey).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def _arr(x: ArrayLike) -> F64:
    return np.asarray(x, dtype=np.float64)


def overshoot_pct(t_s: ArrayLike, y: ArrayLike, y0: float, r: float, t_step_s: float) -> float:
    """Overshoot of ``y`` past the reference ``r`` after a step from ``y0`` at ``t_step_s``."""
    t, yv = _arr(t_s), _arr(y)
    step = r - y0
    if step == 0.0:
        raise ValueError("overshoot is undefined for a zero step")
    after = yv[t >= t_step_s]
    if after.size == 0:
        raise ValueError("no samples after the step")
    beyond = (after - r) * math.copysign(1.0, step)
    return max(0.0, float(beyond.max())) / abs(step) * 100.0


def settling_time_s(t_s: ArrayLike, y: ArrayLike, y0: float, r: float, t_step_s: float,
                    band: float = 0.02) -> float:
    """Time from the step until ``|y - r| <= band |r - y0|`` holds to the end; inf if never."""
    t, yv = _arr(t_s), _arr(y)
    step = abs(r - y0)
    if step == 0.0:
        raise ValueError("settling time is undefined for a zero step")
    mask = t >= t_step_s
    ta, ya = t[mask], yv[mask]
    outside = np.abs(ya - r) > band * step
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last == ta.size - 1:
        return math.inf
    return float(ta[last + 1] - t_step_s)


def rmse(error: ArrayLike) -> float:
    e = _arr(error)
    return float(np.sqrt(np.mean(e * e)))


def ise(error: ArrayLike, dt_s: float) -> float:
    e = _arr(error)
    return float(np.sum(e * e) * dt_s)


def segments(
    labels: Sequence[object] | NDArray[np.generic], value: object
) -> list[tuple[int, int]]:
    """Index ranges [start, end) where ``labels == value``, in order."""
    lab = np.asarray(labels)
    hit = lab == value
    out: list[tuple[int, int]] = []
    i = 0
    n = hit.size
    while i < n:
        if hit[i]:
            j = i
            while j < n and hit[j]:
                j += 1
            out.append((i, j))
            i = j
        else:
            i += 1
    return out


def transitions(t_s: ArrayLike, state: Sequence[object] | NDArray[np.generic], value: object,
                altitude_m: ArrayLike) -> list[dict[str, float]]:
    """Each contiguous segment where ``state == value``: start time, duration (s, the time of
    the first sample after the segment minus the first sample in it) and the largest altitude
    deviation from the altitude at its start (m)."""
    t, h = _arr(t_s), _arr(altitude_m)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    out = []
    for a, b in segments(state, value):
        end_t = float(t[b]) if b < t.size else float(t[b - 1]) + dt
        seg = h[a:b]
        out.append({
            "start_s": float(t[a]),
            "duration_s": end_t - float(t[a]),
            "altitude_change_m": float(np.max(np.abs(seg - seg[0]))),
            "completed": b < t.size,
        })
    return out


def saturation_time_s(saturated: ArrayLike, dt_s: float) -> float:
    return float(np.count_nonzero(np.asarray(saturated, dtype=bool)) * dt_s)


def control_effort(u: ArrayLike, dt_s: float) -> float:
    """Integral of the squared commands, sum over actuators (normalized units)."""
    a = _arr(u)
    return float(np.sum(a * a) * dt_s)


def total_variation(u: ArrayLike) -> float:
    """Sum over time of |u[k+1] - u[k]| (per actuator, summed): a chattering index."""
    a = _arr(u)
    return float(np.sum(np.abs(np.diff(a, axis=0))))
