"""Fractional-power helpers shared by the fixed-time observer and the sliding-mode laws.

``sig^a(x) = |x|^a sign(x)`` elementwise (MODEL.md, eqs. 13-15). Never ``x**a`` on a negative
``x``: for non-integer ``a`` that is NaN (numpy) or complex (Python).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray


@njit(cache=True)
def sig_scalar(x: float, a: float) -> float:
    """``|x|^a sign(x)`` of one float; 0 at 0 for every ``a > 0``."""
    if x > 0.0:
        return float(x**a)
    if x < 0.0:
        return -float((-x) ** a)
    return 0.0


def sig(x: ArrayLike, a: float) -> NDArray[np.float64]:
    """Elementwise ``|x|^a sign(x)`` of an array (any shape, unit of ``x`` to the power ``a``)."""
    xa = np.asarray(x, dtype=np.float64)
    return np.sign(xa) * np.abs(xa) ** a


@njit(cache=True)
def fxt_exponents(upsilon: float) -> tuple[float, float, float, float]:
    """(gamma1, gamma2, xi1, xi2) of eqs. 14-15 for ``upsilon`` in (0, 1)."""
    return upsilon / (2.0 - upsilon), upsilon, (2.0 - upsilon) / upsilon, 2.0 - upsilon


@njit(cache=True)
def fxt_g(e1: float, e2: float, k1: float, k2: float, upsilon: float) -> float:
    """``g1(e) + g2(e)`` of one axis (eqs. 14-15), the bi-limit homogeneous error field.

    g1 = -k1 sig^gamma1(e1) - k2 sig^gamma2(e2) (dominant near 0, degree < 0),
    g2 = -k1 sig^xi1(e1) - k2 sig^xi2(e2) (dominant far away, degree > 0).
    """
    g1e, g2e, x1e, x2e = fxt_exponents(upsilon)
    g1 = -k1 * sig_scalar(e1, g1e) - k2 * sig_scalar(e2, g2e)  # eq. 14
    g2 = -k1 * sig_scalar(e1, x1e) - k2 * sig_scalar(e2, x2e)  # eq. 14
    return g1 + g2
