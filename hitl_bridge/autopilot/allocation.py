"""Weighted-least-squares control allocation (MODEL.md eqs. 52-58, Remark 4).

The allocator turns the desired effort ``v_c = [M_x, M_y, M_z (N m, body FRD), T_RW (N)]`` into
the seven allocated actuators

    u = [delta_a, delta_tr, delta_tl (rad), T1, T2, T3, T4 (N)]

(aileron, right and left A-tail ruddervators - the physical surfaces, so the limits are the
servos' own - and the four lift-rotor thrusts in PX4 quad-X order) by solving

    min ||W_u (u - u_d)||^2 + gamma ||W_v (B u - v_c)||^2   s.t.  lo <= u <= hi       # eq. 57

with W_v = I and W_u = diag(1 / range_i), i.e. the bounded least-squares problem
``min ||A u - b||^2`` with ``A = [sqrt(gamma) B; W_u]``, ``b = [sqrt(gamma) v_c; W_u u_d]``.
It is solved by Härkegård's active-set method (O. Härkegård, CDC 2002, "wls_alloc"), warm
started from the previous solution and working set, each subproblem over the free set solved by
Householder QR of the stacked ``A`` (not the normal equations: gamma = 1e6 squares a condition
number of ~1e5 to ~1e10 there). The pusher thrust T_FW is not allocated (Remark 4):
:meth:`WlsAllocator.pusher_throttle` turns it into the pusher throttle directly.

The hot path is one numba kernel, :func:`wls_allocate`, over a flat parameter array and
preallocated state/work arrays; :class:`WlsAllocator` is the thin stateful shell.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from hitl_bridge.core.config import Invalid, num
from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.params import Motor, VehicleParams

N_U = 7  #: allocated actuators
N_V = 4  #: effort components
N_ROWS = N_U + N_V  #: rows of the stacked least-squares matrix A

#: indices into u
DELTA_A, DELTA_TR, DELTA_TL, T1, T2, T3, T4 = range(N_U)
#: indices into v_c
MX, MY, MZ, T_RW = range(N_V)

#: the flat parameter array (see _pack_params)
PARAMS = PackedLayout("allocator parameters", [
    ("b0", N_V * N_U, "B at q_bar = 0 (rotor columns), 4x7 row-major"),
    ("bq", N_V * N_U, "dB/dq_bar (surface columns), 1/Pa, 4x7 row-major"),
    ("umin", N_U, "position limits, lower"),
    ("umax", N_U, "position limits, upper"),
    ("rate_up", N_U, "rate limits, unit/s"),
    ("rate_down", N_U, "rate limits, unit/s"),
    ("wu", N_U, "W_u diagonal, 1/unit"),
    ("sqrt_gamma", 1, "sqrt of the weight gamma"),
    ("dt", 1, "control step, s"),
])
_P_B0 = PARAMS.offset("b0")
_P_BQ = PARAMS.offset("bq")
_P_UMIN = PARAMS.offset("umin")
_P_UMAX = PARAMS.offset("umax")
_P_RATE_UP = PARAMS.offset("rate_up")
_P_RATE_DOWN = PARAMS.offset("rate_down")
_P_WU = PARAMS.offset("wu")
_P_SQRT_GAMMA = PARAMS.offset("sqrt_gamma")
_P_DT = PARAMS.offset("dt")
_P_LEN = PARAMS.size

#: the flat work array: bounds of the last solve, then scratch
WORK = PackedLayout("allocator work", [
    ("lo", N_U, "lower bounds of the last solve"),
    ("hi", N_U, "upper bounds of the last solve"),
    ("a", N_ROWS * N_U, "stacked A, N_ROWS x N_U row-major"),
    ("b", N_ROWS, "stacked b"),
    ("d", N_ROWS, "residual d = b - A u"),
    ("q", N_ROWS * N_U, "QR scratch of the free columns, N_ROWS x N_U row-major"),
    ("r", N_ROWS, "right-hand side being reduced by the reflections"),
    ("p", N_U, "step p"),
    ("coln", N_U, "column norms of A (optimality tolerance)"),
])
_W_LO = WORK.offset("lo")
_W_HI = WORK.offset("hi")
_W_A = WORK.offset("a")
_W_B = WORK.offset("b")
_W_D = WORK.offset("d")
_W_Q = WORK.offset("q")
_W_R = WORK.offset("r")
_W_P = WORK.offset("p")
_W_COLN = WORK.offset("coln")
_W_LEN = WORK.size

#: kernel status codes
STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_BAD_Q_BAR = 2

# Tolerance of the Lagrange-multiplier test, relative to ||a_i|| (||b|| + ||A u||): the
# round-off level of lambda_i = ws_i (A^T d)_i, since d = b - A u cancels terms of size ||b||.
# It must stay near eps: freeing bound i can lower the cost by up to lambda_i^2 / w_i^2 (the
# curvature along any direction that moves u_i is at least w_i^2, from the W_u rows), and w_i^2
# is small (1.4e-4 / N^2 for a rotor), so a loose tolerance (1e-12 was tried) leaves relative
# cost errors of 1e-5 on the table. Near eps a degenerate bound may be freed and re-added on
# noise; that costs iterations (bounded, counted), never feasibility.
_LAMBDA_RTOL = 1e-15


class AllocationMode(enum.Enum):
    """Which actuators the allocator may use (MODEL.md, flight modes)."""

    #: rotary wing: lift rotors and surfaces (the pusher is off, see pusher_throttle)
    RW = 0
    #: transition: everything
    TRANSITION = 1
    #: fixed wing: lift rotors off (upper bound 0), surfaces only
    FW = 2


@dataclass(frozen=True, kw_only=True)
class AllocatorParams:
    """Settings of the WLS allocator (embedded in the autopilot configuration).

    The thrust rate limits default to the steepest slope of the motor's own step response:
    with the first-order lag w' = (w_cmd - w) / tau and T = c_T w^2, a full-range step has
    dT/dt = 2 c_T w (w_max - w) / tau, largest at w = w_max / 2, where it is
    T_max / (2 tau) (tau_up for rising, tau_down for falling thrust). Near hover (w ~ 0.56 w_max)
    the true slope is within 2 % of that figure.
    """

    #: weight of the effort error against the actuator preference (tau in MODEL.md), eq. 57
    gamma: float = num(1e6, gt=0)
    #: active-set iterations per solve; when reached the current feasible iterate is returned
    max_iterations: int = num(100, ge=1, le=10000)
    #: lift-thrust rate limit for rising thrust, N/s; None derives T_max / (2 tau_up)
    lift_thrust_rate_up_n_s: float | None = num(None, gt=0)
    #: lift-thrust rate limit for falling thrust, N/s; None derives T_max / (2 tau_down)
    lift_thrust_rate_down_n_s: float | None = num(None, gt=0)

    def validate(self) -> None:
        if not 1.0 <= self.gamma <= 1e12:
            # Below 1 the effort error stops dominating; above 1e12 sqrt(gamma) B swamps W_u in
            # double precision and the secondary objective is lost to round-off.
            raise Invalid("gamma", "a number in [1, 1e12]", self.gamma)


# --------------------------------------------------------------------------- thrust <-> throttle
def max_thrust_n(motor: Motor) -> float:
    """Thrust at full throttle, N: T_max = c_T (k_m + k_b)^2 (eqs. 2-3)."""
    return motor.c_t_n_per_rad_s2 * (motor.k_m_rad_s + motor.k_b_rad_s) ** 2


def thrust_to_throttle(thrust_n: float, motor: Motor) -> float:
    """Throttle in [0, 1] that gives ``thrust_n`` (N) in steady state: inverts
    T = c_T (k_m delta + k_b)^2. Thrust below the zero-throttle thrust c_T k_b^2 gives 0, above
    T_max gives 1. Raises ValueError on a non-finite thrust."""
    if not math.isfinite(thrust_n):
        raise ValueError(f"thrust_n must be finite, got {thrust_n!r}")
    omega_rad_s = math.sqrt(max(thrust_n, 0.0) / motor.c_t_n_per_rad_s2)
    delta = (omega_rad_s - motor.k_b_rad_s) / motor.k_m_rad_s
    return min(max(delta, 0.0), 1.0)


def throttle_to_thrust(throttle: float, motor: Motor) -> float:
    """Steady-state thrust, N, of a throttle in [0, 1] (clipped): c_T (k_m delta + k_b)^2."""
    if not math.isfinite(throttle):
        raise ValueError(f"throttle must be finite, got {throttle!r}")
    delta = min(max(throttle, 0.0), 1.0)
    return motor.c_t_n_per_rad_s2 * (motor.k_m_rad_s * delta + motor.k_b_rad_s) ** 2


# --------------------------------------------------------------------------- kernel
@njit(cache=True)
def effectiveness_into(p: NDArray[np.float64], q_bar_pa: float, b_out: NDArray[np.float64]) -> None:
    """B(q_bar) = B0 + q_bar dB/dq_bar into ``b_out`` (4, 7); rows [M_x, M_y, M_z, T_RW]."""
    for r in range(N_V):
        for c in range(N_U):
            k = r * N_U + c
            b_out[r, c] = p[_P_B0 + k] + q_bar_pa * p[_P_BQ + k]


@njit(cache=True)
def _free_step(w: NDArray[np.float64], ws: NDArray[np.int64]) -> None:
    """Step p minimizing ||A_F p_F - d|| over the free set F (ws == 0), p = 0 elsewhere.

    Householder QR of the free columns of the stacked A. The heavily weighted rows
    (sqrt(gamma) B) come first, the order in which Householder QR of a stiff weighted problem
    stays accurate (Powell & Reid); A_F has full column rank because W_u is diagonal positive.
    """
    nf = 0
    for j in range(N_U):
        w[_W_P + j] = 0.0
        if ws[j] == 0:
            for i in range(N_ROWS):
                w[_W_Q + i * N_U + nf] = w[_W_A + i * N_U + j]
            nf += 1
    if nf == 0:
        return
    for i in range(N_ROWS):
        w[_W_R + i] = w[_W_D + i]
    for k in range(nf):
        # Reflector H = I - 2 v v^T / (v^T v) with v = x - alpha e_1, alpha = -sign(x_0) |x|.
        norm2 = 0.0
        for i in range(k, N_ROWS):
            x = w[_W_Q + i * N_U + k]
            norm2 += x * x
        norm = math.sqrt(norm2)
        x0 = w[_W_Q + k * N_U + k]
        alpha = -norm if x0 >= 0.0 else norm
        v0 = x0 - alpha
        # v^T v = norm2 - x0^2 + v0^2 = 2 norm (norm + |x0|)
        vtv = norm2 - x0 * x0 + v0 * v0
        if vtv > 0.0:
            w[_W_Q + k * N_U + k] = v0  # store v in place below the diagonal
            for c in range(k + 1, nf):
                s = 0.0
                for i in range(k, N_ROWS):
                    s += w[_W_Q + i * N_U + k] * w[_W_Q + i * N_U + c]
                f = 2.0 * s / vtv
                for i in range(k, N_ROWS):
                    w[_W_Q + i * N_U + c] -= f * w[_W_Q + i * N_U + k]
            s = 0.0
            for i in range(k, N_ROWS):
                s += w[_W_Q + i * N_U + k] * w[_W_R + i]
            f = 2.0 * s / vtv
            for i in range(k, N_ROWS):
                w[_W_R + i] -= f * w[_W_Q + i * N_U + k]
        w[_W_Q + k * N_U + k] = alpha  # R's diagonal
    # Back substitution R p_F = (Q^T d)[:nf]; R's diagonal is nonzero (full column rank).
    for k in range(nf - 1, -1, -1):
        s = w[_W_R + k]
        for c in range(k + 1, nf):
            s -= w[_W_Q + k * N_U + c] * w[_W_R + c]
        w[_W_R + k] = s / w[_W_Q + k * N_U + k]
    k = 0
    for j in range(N_U):
        if ws[j] == 0:
            w[_W_P + j] = w[_W_R + k]
            k += 1


@njit(cache=True)
def _residual(w: NDArray[np.float64], u: NDArray[np.float64]) -> None:
    """d = b - A u, from scratch (no accumulated round-off of incremental updates)."""
    for i in range(N_ROWS):
        s = w[_W_B + i]
        for j in range(N_U):
            s -= w[_W_A + i * N_U + j] * u[j]
        w[_W_D + i] = s


@njit(cache=True)
def wls_allocate(
    p: NDArray[np.float64],
    q_bar_pa: float,
    mode: int,
    v: NDArray[np.float64],
    u_d: NDArray[np.float64],
    max_iterations: int,
    u: NDArray[np.float64],
    ws: NDArray[np.int64],
    w: NDArray[np.float64],
) -> tuple[int, int, bool, bool]:
    """One allocation step (eqs. 52-58). Pure apart from the in/out arrays.

    Args:
        p: flat parameters (_P_LEN,), see WlsAllocator.
        q_bar_pa: dynamic pressure, Pa (>= 0).
        mode: AllocationMode value.
        v: desired effort (4,) [M_x, M_y, M_z N m (FRD), T_RW N].
        u_d: preferred actuators (7,) [rad x3, N x4].
        max_iterations: active-set iteration budget.
        u: in: previous solution (7,); out: the new solution, lo <= u <= hi exactly.
        ws: in/out working set (7,): -1 at lower bound, +1 at upper, 0 free.
        w: work array (_W_LEN,); out: the bounds lo, hi of this step.

    Returns:
        (status, iterations, iteration_limit_hit, saturated). With a nonzero status nothing
        but ``w`` is touched. ``saturated``: some actuator whose range is not collapsed sits
        on an active bound.
    """
    if not (q_bar_pa >= 0.0 and math.isfinite(q_bar_pa)):
        return STATUS_BAD_Q_BAR, 0, False, False
    for i in range(N_V):
        if not math.isfinite(v[i]):
            return STATUS_NONFINITE, 0, False, False
    for j in range(N_U):
        if not math.isfinite(u_d[j]):
            return STATUS_NONFINITE, 0, False, False

    # Bounds of this step, eq. 55: position (mode) limits intersected with the rate window.
    dt = p[_P_DT]
    for j in range(N_U):
        umin = p[_P_UMIN + j]
        umax = p[_P_UMAX + j]
        if mode == 2 and j >= T1:
            umax = 0.0  # FW: lift rotors off
        lo = max(umin, u[j] - p[_P_RATE_DOWN + j] * dt)
        hi = min(umax, u[j] + p[_P_RATE_UP + j] * dt)
        if lo > hi:
            # Only after a mode switch moved the range past the previous command: jump to the
            # nearest end of the range (the motor's own lag does the ramp).
            lo = umax if u[j] > umax else umin
            hi = lo
        w[_W_LO + j] = lo
        w[_W_HI + j] = hi

    # Stacked problem A = [sqrt(gamma) B; W_u], b = [sqrt(gamma) v; W_u u_d], eq. 58.
    sg = p[_P_SQRT_GAMMA]
    for r in range(N_V):
        for c in range(N_U):
            k = r * N_U + c
            w[_W_A + k] = sg * (p[_P_B0 + k] + q_bar_pa * p[_P_BQ + k])
        w[_W_B + r] = sg * v[r]
    for r in range(N_U):
        row = N_V + r
        for c in range(N_U):
            w[_W_A + row * N_U + c] = 0.0
        w[_W_A + row * N_U + r] = p[_P_WU + r]
        w[_W_B + row] = p[_P_WU + r] * u_d[r]
    bnorm2 = 0.0
    for i in range(N_ROWS):
        bnorm2 += w[_W_B + i] * w[_W_B + i]
    for j in range(N_U):
        s = 0.0
        for i in range(N_ROWS):
            s += w[_W_A + i * N_U + j] ** 2
        w[_W_COLN + j] = math.sqrt(s)

    # Warm start (Härkegård): previous point clipped, previous working set kept.
    for j in range(N_U):
        lo = w[_W_LO + j]
        hi = w[_W_HI + j]
        if lo == hi:
            ws[j] = -1  # collapsed range: fixed for the whole solve
        if ws[j] == -1:
            u[j] = lo
        elif ws[j] == 1:
            u[j] = hi
        else:
            u[j] = min(max(u[j], lo), hi)
    _residual(w, u)

    iterations = 0
    converged = False
    while iterations < max_iterations:
        iterations += 1
        _free_step(w, ws)
        feasible = True
        for j in range(N_U):
            if ws[j] == 0:
                x = u[j] + w[_W_P + j]
                if x < w[_W_LO + j] or x > w[_W_HI + j]:
                    feasible = False
                    break
        if feasible:
            for j in range(N_U):
                if ws[j] == 0:
                    u[j] += w[_W_P + j]
            _residual(w, u)
            # Lagrange multipliers lambda_i = ws_i (A^T d)_i; all >= 0 is optimal (KKT).
            anorm_u2 = 0.0
            for i in range(N_ROWS):
                r_i = w[_W_B + i] - w[_W_D + i]  # (A u)_i
                anorm_u2 += r_i * r_i
            scale = math.sqrt(bnorm2) + math.sqrt(anorm_u2)
            worst = 0.0
            i_worst = -1
            for j in range(N_U):
                if ws[j] != 0 and w[_W_LO + j] < w[_W_HI + j]:
                    g = 0.0
                    for i in range(N_ROWS):
                        g += w[_W_A + i * N_U + j] * w[_W_D + i]
                    lam = ws[j] * g
                    if lam < -_LAMBDA_RTOL * w[_W_COLN + j] * scale and lam < worst:
                        worst = lam
                        i_worst = j
            if i_worst < 0:
                converged = True
                break
            ws[i_worst] = 0
        else:
            # Step to the first bound met along p and add it to the working set.
            # Some free u_j + p_j is out of bounds, so some distance is < 1; starting above 1
            # keeps round-off (a distance computed as exactly 1) from losing that constraint.
            alpha = 2.0
            i_alpha = -1
            for j in range(N_U):
                if ws[j] == 0:
                    pj = w[_W_P + j]
                    if pj < 0.0:
                        dist = (w[_W_LO + j] - u[j]) / pj
                    elif pj > 0.0:
                        dist = (w[_W_HI + j] - u[j]) / pj
                    else:
                        continue
                    if dist < alpha:
                        alpha = dist
                        i_alpha = j
            alpha = min(alpha, 1.0)
            for j in range(N_U):
                if ws[j] == 0:
                    # Clip: alpha is the smallest distance, so only round-off can overshoot.
                    u[j] = min(max(u[j] + alpha * w[_W_P + j], w[_W_LO + j]), w[_W_HI + j])
            if i_alpha >= 0:
                if w[_W_P + i_alpha] < 0.0:
                    ws[i_alpha] = -1
                    u[i_alpha] = w[_W_LO + i_alpha]
                else:
                    ws[i_alpha] = 1
                    u[i_alpha] = w[_W_HI + i_alpha]
            _residual(w, u)

    saturated = False
    for j in range(N_U):
        if ws[j] != 0 and w[_W_LO + j] < w[_W_HI + j]:
            saturated = True
    return STATUS_OK, iterations, not converged, saturated


# --------------------------------------------------------------------------- shell
def _pack_params(
    vehicle: VehicleParams, params: AllocatorParams, dt_s: float
) -> NDArray[np.float64]:
    """The flat parameter array of the kernel, from the vehicle and allocator configs."""
    aero = vehicle.aero
    prop = vehicle.propulsion
    surf = vehicle.surfaces
    p = np.zeros(_P_LEN)
    b0 = np.zeros((N_V, N_U))
    bq = np.zeros((N_V, N_U))
    sb = aero.wing_area_m2 * aero.span_m
    sc = aero.wing_area_m2 * aero.chord_m
    # M_delta (eq. 9) per Pa with delta_e = (tr + tl)/2, delta_r = (tr - tl)/2 (A-tail mix).
    bq[MX, DELTA_A] = sb * aero.C_ell_delta_a
    bq[MZ, DELTA_A] = sb * aero.C_n_delta_a
    for col, sign_r in ((DELTA_TR, 0.5), (DELTA_TL, -0.5)):
        bq[MX, col] = sb * aero.C_ell_delta_r * sign_r
        bq[MY, col] = sc * aero.C_m_delta_e * 0.5
        bq[MZ, col] = sb * aero.C_n_delta_r * sign_r
    # Lift rotors: thrust T along -z_b at r gives r x [0, 0, -T] = T [-r_y, r_x, 0]; the drag
    # torque reacts on the body along the spin axis: a rotor turning CCW seen from above (spin
    # vector -z_b) pushes the body clockwise seen from above, +M_z, of k T, k = c_M / c_T.
    k_m = prop.lift_motor.c_m_nm_per_rad_s2 / prop.lift_motor.c_t_n_per_rad_s2
    for i, rotor in enumerate(prop.lift_rotors):
        rx, ry, _rz = rotor.position_frd_m
        col = T1 + i
        b0[MX, col] = -ry
        b0[MY, col] = rx
        b0[MZ, col] = k_m if rotor.spin == "ccw" else -k_m
        b0[T_RW, col] = 1.0
    p[_P_B0:_P_B0 + N_V * N_U] = b0.ravel()
    p[_P_BQ:_P_BQ + N_V * N_U] = bq.ravel()

    t_max = max_thrust_n(prop.lift_motor)
    umax = np.array([math.radians(s.max_deflection_deg)
                     for s in (surf.aileron, surf.ruddervator_right, surf.ruddervator_left)]
                    + [t_max] * 4)
    umin = np.concatenate([-umax[:3], np.zeros(4)])
    rate_s = [math.radians(s.max_rate_deg_s)
              for s in (surf.aileron, surf.ruddervator_right, surf.ruddervator_left)]
    up = params.lift_thrust_rate_up_n_s
    down = params.lift_thrust_rate_down_n_s
    rate_up = t_max / (2.0 * prop.lift_motor.tau_up_s) if up is None else up
    rate_down = t_max / (2.0 * prop.lift_motor.tau_down_s) if down is None else down
    p[_P_UMIN:_P_UMIN + N_U] = umin
    p[_P_UMAX:_P_UMAX + N_U] = umax
    p[_P_RATE_UP:_P_RATE_UP + N_U] = rate_s + [rate_up] * 4
    p[_P_RATE_DOWN:_P_RATE_DOWN + N_U] = rate_s + [rate_down] * 4
    p[_P_WU:_P_WU + N_U] = 1.0 / (umax - umin)  # W_u: each actuator normalized by its range
    p[_P_SQRT_GAMMA] = math.sqrt(params.gamma)
    p[_P_DT] = dt_s
    return p


def _as_vector(x: object, n: int, name: str) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(x, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    return arr


class WlsAllocator:
    """Stateful shell of :func:`wls_allocate`: keeps the previous solution and working set.

    ``dt_s`` is the allocation period, s (it sets the rate windows of eq. 55).

    After each :meth:`solve`: ``iterations`` (that solve), ``iteration_limit_hits`` (total since
    construction), ``saturated`` (some actuator with a non-collapsed range is on an active
    bound: the effort may not be met, for the controller's anti-windup), ``solves``.
    """

    def __init__(self, vehicle: VehicleParams, params: AllocatorParams, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive finite period in s, got {dt_s!r}")
        self.vehicle = vehicle
        self.params = params
        self.dt_s = float(dt_s)
        self._p = _pack_params(vehicle, params, self.dt_s)
        #: lift rotors (0..3) the allocator no longer uses (:meth:`set_failed_rotors`)
        self.failed_rotors: frozenset[int] = frozenset()
        self._max_iter = int(params.max_iterations)
        self._u = np.zeros(N_U)
        self._ws = np.zeros(N_U, dtype=np.int64)
        self._w = np.zeros(_W_LEN)
        self._u_d_zero = np.zeros(N_U)
        self.iterations = 0
        self.iteration_limit_hits = 0
        self.saturated = False
        self.solves = 0
        self.reset()

    # -- configuration views
    @property
    def packed_params(self) -> NDArray[np.float64]:
        """The flat parameter array the kernels read (rewritten in place by set_params)."""
        return self._p

    @property
    def u_min(self) -> NDArray[np.float64]:
        """Position limits (7,) [rad x3, N x4], before mode and rate limits."""
        return self._p[_P_UMIN:_P_UMIN + N_U].copy()

    @property
    def u_max(self) -> NDArray[np.float64]:
        """Position limits (7,) [rad x3, N x4], before mode and rate limits."""
        return self._p[_P_UMAX:_P_UMAX + N_U].copy()

    @property
    def rate_up(self) -> NDArray[np.float64]:
        """Rate limits for increasing u (7,), [rad/s x3, N/s x4]."""
        return self._p[_P_RATE_UP:_P_RATE_UP + N_U].copy()

    @property
    def rate_down(self) -> NDArray[np.float64]:
        """Rate limits for decreasing u (7,), [rad/s x3, N/s x4]."""
        return self._p[_P_RATE_DOWN:_P_RATE_DOWN + N_U].copy()

    @property
    def w_u(self) -> NDArray[np.float64]:
        """Diagonal of W_u (7,), 1 / (u_max - u_min)."""
        return self._p[_P_WU:_P_WU + N_U].copy()

    # -- state views
    @property
    def u_prev(self) -> NDArray[np.float64]:
        """Last solution (7,) [rad x3, N x4]; the centre of the next rate window."""
        return self._u.copy()

    @property
    def working_set(self) -> NDArray[np.int64]:
        """Active bounds of the last solve (7,): -1 lower, +1 upper, 0 free."""
        return self._ws.copy()

    @property
    def lower_bound(self) -> NDArray[np.float64]:
        """Bounds lo (7,) of the last solve (position, mode and rate limits combined)."""
        return self._w[_W_LO:_W_LO + N_U].copy()

    @property
    def upper_bound(self) -> NDArray[np.float64]:
        """Bounds hi (7,) of the last solve (position, mode and rate limits combined)."""
        return self._w[_W_HI:_W_HI + N_U].copy()

    @property
    def saturated_mask(self) -> NDArray[np.bool_]:
        """Actuators (7,) on an active bound in the last solve, collapsed ranges excluded."""
        lo = self._w[_W_LO:_W_LO + N_U]
        hi = self._w[_W_HI:_W_HI + N_U]
        return np.asarray((self._ws != 0) & (lo < hi))

    def set_params(self, params: AllocatorParams) -> None:
        """Use ``params`` from the next solve on (in flight: the packed parameter array is
        rewritten in place, so views of it stay valid; the working set is kept)."""
        self._p[:] = _pack_params(self.vehicle, params, self.dt_s)
        self._apply_failed_rotors()
        self._max_iter = int(params.max_iterations)
        self.params = params

    def set_failed_rotors(self, rotors: frozenset[int] | set[int] | tuple[int, ...]) -> None:
        """Stop using the lift rotors ``rotors`` (indices 0..3, PX4 quad-X order; empty: all
        rotors back), from the next solve on: their effectiveness columns become zero and their
        thrust range collapses to 0, so the solve fixes them at 0 and spreads the effort over
        what is left (what an autopilot does once it has declared a motor lost: PX4's control
        allocator drops a failed motor from its effectiveness matrix). W_u keeps the nominal
        ranges, so the other actuators' weights do not change. The packed array is rewritten in
        place (views of it stay valid)."""
        failed = frozenset(int(i) for i in rotors)
        if not failed <= {0, 1, 2, 3}:
            raise ValueError(f"lift rotors are 0..3, got {sorted(failed)}")
        self.failed_rotors = failed
        nominal = _pack_params(self.vehicle, self.params, self.dt_s)
        self._p[_P_B0:_P_BQ] = nominal[_P_B0:_P_BQ]
        self._p[_P_UMAX:_P_UMAX + N_U] = nominal[_P_UMAX:_P_UMAX + N_U]
        self._apply_failed_rotors()

    def _apply_failed_rotors(self) -> None:
        for i in self.failed_rotors:
            col = T1 + i
            for r in range(N_V):
                self._p[_P_B0 + r * N_U + col] = 0.0
            self._p[_P_UMAX + col] = 0.0

    def reset(self, u0: NDArray[np.float64] | None = None) -> None:
        """Forget the working set; the previous solution becomes ``u0`` (7,) or zeros.

        Raises ValueError if ``u0`` has the wrong shape, is not finite or lies outside the
        position limits.
        """
        if u0 is None:
            self._u[:] = 0.0
        else:
            arr = np.asarray(u0, dtype=np.float64)
            if arr.shape != (N_U,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"u0 must be a finite array of shape (7,), got {arr!r}")
            if np.any(arr < self._p[_P_UMIN:_P_UMIN + N_U]) or np.any(
                arr > self._p[_P_UMAX:_P_UMAX + N_U]
            ):
                raise ValueError(f"u0 must lie within the position limits, got {arr!r}")
            self._u[:] = arr
        self._ws[:] = 0
        self.saturated = False
        self.iterations = 0

    def effectiveness(self, q_bar_pa: float) -> NDArray[np.float64]:
        """B(q_bar) (4, 7): rows [M_x, M_y, M_z (N m, FRD), T_RW (N)] per unit of
        u = [delta_a, delta_tr, delta_tl (rad), T1..T4 (N)], at dynamic pressure ``q_bar_pa``."""
        if not (math.isfinite(q_bar_pa) and q_bar_pa >= 0.0):
            raise ValueError(f"q_bar_pa must be finite and >= 0, got {q_bar_pa!r}")
        b = np.empty((N_V, N_U))
        effectiveness_into(self._p, float(q_bar_pa), b)
        return b

    def solve(
        self,
        v_c: ArrayLike,
        q_bar_pa: float,
        mode: AllocationMode,
        u_d: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Allocate the effort ``v_c`` (4,) [M_x, M_y, M_z N m (FRD), T_RW N] at dynamic
        pressure ``q_bar_pa`` (Pa) in ``mode``; ``u_d`` (7,) is the preferred u (default 0:
        surfaces neutral, least thrust). Returns u (7,) [delta_a, delta_tr, delta_tl rad,
        T1..T4 N], always within this step's bounds.

        Raises ValueError on a wrong shape, a non-finite ``v_c`` or ``u_d``, a negative or
        non-finite ``q_bar_pa``; the previous solution and working set are then unchanged.
        """
        # Fast path for the usual float64 arrays; the kernel does no bounds checking.
        if not (type(v_c) is np.ndarray and v_c.shape == (N_V,) and v_c.dtype == np.float64):
            v_c = _as_vector(v_c, N_V, "v_c")
        if u_d is None:
            u_d = self._u_d_zero
        elif not (type(u_d) is np.ndarray and u_d.shape == (N_U,) and u_d.dtype == np.float64):
            u_d = _as_vector(u_d, N_U, "u_d")
        status, n_iter, hit, sat = wls_allocate(
            self._p, float(q_bar_pa), mode.value, v_c, u_d, self._max_iter, self._u, self._ws,
            self._w,
        )
        if status != STATUS_OK:
            self._raise_bad_input(status, v_c, q_bar_pa, u_d)
        self.iterations = n_iter
        self.saturated = sat
        self.solves += 1
        if hit:
            self.iteration_limit_hits += 1
        return self._u.copy()

    @staticmethod
    def _raise_bad_input(
        status: int, v_c: NDArray[np.float64], q_bar_pa: float, u_d: NDArray[np.float64]
    ) -> None:
        if status == STATUS_BAD_Q_BAR:
            raise ValueError(f"q_bar_pa must be finite and >= 0, got {q_bar_pa!r}")
        raise ValueError(f"v_c and u_d must be finite, got v_c={v_c!r}, u_d={u_d!r}")

    def pusher_throttle(self, thrust_fw_n: float, mode: AllocationMode) -> float:
        """Pusher (rotor 5) throttle in [0, 1] for the thrust T_FW (N), not allocated (Remark 4).
        RW mode keeps the pusher off."""
        if mode is AllocationMode.RW:
            if not math.isfinite(thrust_fw_n):
                raise ValueError(f"thrust_fw_n must be finite, got {thrust_fw_n!r}")
            return 0.0
        return thrust_to_throttle(thrust_fw_n, self.vehicle.propulsion.pusher_motor)

    def lift_throttles(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Throttles (4,) in [0, 1] of the lift rotors for a solution u (7,)."""
        motor = self.vehicle.propulsion.lift_motor
        return np.array([thrust_to_throttle(float(t), motor) for t in u[T1:T1 + 4]])


__doc__ = f"{__doc__}\n{PARAMS.table()}\n\n{WORK.table()}\n"
