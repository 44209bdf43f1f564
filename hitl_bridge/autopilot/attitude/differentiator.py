"""Han's tracking differentiator (TD), discrete form, vectorized over the three attitude axes.

x1 <- x1 + h x2,  x2 <- x2 + h fhan(x1 - v, x2, r, h0),  h0 >= h        (paper ref. [55])

``x1`` tracks the input ``v``, ``x2`` its derivative, and ``fhan`` (the acceleration the TD
applies, at most ``r``) is the derivative of ``x2``. The controllers use ONE TD per signal and
read all three outputs: on the attitude reference the triple (x1, x2, fhan) is a consistent
(Theta_d, Theta_d-dot, Theta_d-ddot) with bounded acceleration ``r`` (Han's "arranging the
transient"); on the observer output ``y`` only ``x2`` (= y-dot) is used. One second-order TD
rather than two in cascade: the cascade would differentiate an already lagged ``x2`` once more
and its Theta_d-ddot would not be the derivative of the Theta_d-dot it is used with.

For small errors ``fhan`` is linear, ``-(e + 2 h0 x2)/h0^2``: a critically damped filter with a
double pole at -1/h0 (so ``h0`` is the noise-filtering time constant); with ``h0 = h`` the
discrete TD is dead-beat. State layout of a TD: a (3, 3) array, rows x1, x2, fhan.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.rotations import wrap_pi_nb

TD_X1, TD_X2, TD_ACC = 0, 1, 2


@njit(cache=True)
def _fsg(x: float, d: float) -> float:
    return 0.5 * float(np.sign(x + d) - np.sign(x - d))


@njit(cache=True)
def fhan(x1: float, x2: float, r: float, h0: float) -> float:
    """Han's discrete time-optimal synthesis function (Han 2009, eq. 21), unit of ``r``.

    ``x1``: tracking error (input minus target sign convention: x1 - v), ``x2``: its rate,
    ``r`` > 0 the acceleration bound, ``h0`` > 0 the filter factor (s).
    """
    d = r * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + float(np.sign(y)) * (a1 - d) * 0.5
    fy = _fsg(y, d)
    a = (a0 + y) * fy + a2 * (1.0 - fy)
    fa = _fsg(a, d)
    return -r * (a / d) * fa - r * float(np.sign(a)) * (1.0 - fa)


@njit(cache=True)
def td_reset(state: NDArray[np.float64], v: NDArray[np.float64]) -> None:
    """Start the TD at rest on ``v`` (3,): x1 = v, x2 = 0, fhan = 0."""
    for i in range(3):
        state[TD_X1, i] = v[i]
        state[TD_X2, i] = 0.0
        state[TD_ACC, i] = 0.0


@njit(cache=True)
def td_step(
    state: NDArray[np.float64], v: NDArray[np.float64], r: float, h0: float, h: float,
    wrap_yaw: bool, r_yaw: float = -1.0,
) -> None:
    """Advance the (3, 3) TD ``state`` by one step ``h`` (s) towards input ``v`` (3,), in place.

    With ``wrap_yaw`` axis 2 is an angle: its error is wrapped to [-pi, pi) and x1 stays wrapped,
    so a yaw reference crossing +-180 deg does not make the TD slew the long way round.
    ``r_yaw`` > 0 replaces ``r`` on axis 2.
    """
    for i in range(3):
        err = state[TD_X1, i] - v[i]
        if wrap_yaw and i == 2:
            err = wrap_pi_nb(err)
        acc = fhan(err, state[TD_X2, i], r_yaw if (i == 2 and r_yaw > 0.0) else r, h0)
        x1 = state[TD_X1, i] + h * state[TD_X2, i]
        if wrap_yaw and i == 2:
            x1 = wrap_pi_nb(x1)
        state[TD_X1, i] = x1
        state[TD_X2, i] = state[TD_X2, i] + h * acc
        state[TD_ACC, i] = acc


class TrackingDifferentiator:
    """Stateful shell of :func:`td_step` for standalone use (tests, tools).

    ``r``: acceleration bound (unit of v per s^2), ``h0_s`` >= ``h_s`` the filter factor (s),
    ``h_s`` the step (s). Raises ``ValueError`` on non-positive or non-finite parameters or
    ``h0_s < h_s``.
    """

    def __init__(self, r: float, h0_s: float, h_s: float, wrap_yaw: bool = False) -> None:
        check_td_params(r, h0_s, h_s)
        self.r = float(r)
        self.h0_s = float(h0_s)
        self.h_s = float(h_s)
        self.wrap_yaw = bool(wrap_yaw)
        self.state = np.zeros((3, 3))

    def reset(self, v: NDArray[np.float64]) -> None:
        """Rest on ``v`` (3,)."""
        td_reset(self.state, np.asarray(v, dtype=np.float64))

    def step(self, v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                      NDArray[np.float64]]:
        """One step towards ``v`` (3,); returns copies of (x1, x2, fhan), each (3,)."""
        td_step(self.state, np.asarray(v, dtype=np.float64), self.r, self.h0_s, self.h_s,
                self.wrap_yaw)
        st = self.state
        return (np.array(st[TD_X1], dtype=np.float64), np.array(st[TD_X2], dtype=np.float64),
                np.array(st[TD_ACC], dtype=np.float64))


def check_td_params(r: float, h0_s: float, h_s: float) -> None:
    """Raise ``ValueError`` unless r > 0, h_s > 0 and h0_s >= h_s (all finite)."""
    if not (math.isfinite(r) and r > 0.0):
        raise ValueError(f"tracking differentiator: r must be finite and > 0, got {r!r}")
    if not (math.isfinite(h_s) and h_s > 0.0):
        raise ValueError(f"tracking differentiator: step h must be finite and > 0, got {h_s!r}")
    if not (math.isfinite(h0_s) and h0_s >= h_s):
        raise ValueError(
            f"tracking differentiator: h0 = {h0_s!r} s must be >= the step h = {h_s!r} s"
        )
