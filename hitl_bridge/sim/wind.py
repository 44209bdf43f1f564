"""Wind and the paper's disturbances (MODEL.md, "Disturbances used in the paper's tests").

:class:`WindModel` produces, every physics step, one flat array (13,) the plant reads:

====== ======================================================================== ==========
index  quantity                                                                  unit
====== ======================================================================== ==========
0:3    wind NED = steady + discrete (1 - cos) gust                               m/s
3:6    Dryden linear turbulence u_g, v_g, w_g along body axes FRD                m/s
6:9    Dryden angular turbulence p_g, q_g, r_g, body FRD                         rad/s
9:12   disturbance moment M_d(t), body FRD (Section 4.1)                         N m
12     aerodynamic-coefficient scale 1 + A sin(2 pi f t) (Section 4.1)           1
====== ======================================================================== ==========

Dryden turbulence, **MIL-F-8785C** form and low-altitude (h < 1000 ft) scales and intensities::

    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2          (h, L in ft, then metres)
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + L_u/V s)
    H_v(s) = sigma_v sqrt(L_v / (pi V)) (1 + sqrt(3) L_v/V s) / (1 + L_v/V s)^2      (w alike)
    H_p(s) = sigma_w sqrt(0.8 / V) (pi / (4 b))^(1/6) / (L_w^(1/3) (1 + 4 b/(pi V) s))
    H_q(s) = -(s / V) / (1 + 4 b/(pi V) s) H_w(s)
    H_r(s) = +(s / V) / (1 + 3 b/(pi V) s) H_v(s)

Why this form: MODEL.md names MIL-F-8785C, and its angular filters are written with its own L_w.
MIL-HDBK-1797 writes the same spectra with 2 L_v, 2 L_w in the filters and defines its lengths
half as long (L_w = h/2); mixing one standard's lengths with the other's formulas doubles the
scale lengths, the classic Dryden bug. The signs of q_g and r_g follow Etkin's gradients
(q_g = -dw_g/dx, r_g = +dv_g/dx) with Taylor's frozen field d/dx = (1/V) d/dt; the sign does
not change any spectrum.

In the MIL form those filters give the intensity sigma^2 when driven by white noise of two-sided
spectral density pi (hence "discrete white noise of variance pi/T_s" for an Euler or Tustin
realisation). Here u, v, w and p are discretised **exactly** instead (zero-order-hold-free,
Van Loan's covariance of the sampled continuous process, in closed form): each filter's state is
scaled by sqrt(tau) so that its stationary covariance does not depend on tau = L/V, and the
sampled output has variance sigma^2 exactly, whatever T_s/tau (no Tustin warping bias; the
state covariance is independent of V and h, so V and h may change every step). The derivative
filters of q and r act on the sampled w_g and v_g sequences and are discretised by Tustin; their
warping bias is O(T_s / tau_q) (tests/sim/test_wind.py quantifies it). The filters start in their
stationary distribution.

Choices: V is floored at ``min_airspeed_m_s`` (hover); h is clamped to [10 ft, 1000 ft] (below
10 ft the low-altitude lengths go to zero; above 1000 ft the medium/high-altitude model, not
implemented, would take over - the low-altitude formulas meet it at 1000 ft with
L_u = L_v = L_w = 1000 ft and sigma_u = sigma_v = sigma_w).

Discrete gust (MIL-F-8785C): v_i = 0 before start, A_i/2 (1 - cos(pi x / d_i)) for 0 <= x <= d_i,
A_i after, where x is the distance flown since ``start_s``, x = integral of max(ground speed,
``min_speed_m_s``) dt (backward rectangle at the step times, exact for constant speed).
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.params import Wind
from hitl_bridge.model.layout import N_WIND, W_MOMENT, W_NED, W_SCALE, W_TURB, W_TURB_RATE

F64 = NDArray[np.float64]

FT_M = 0.3048
NOISE_BLOCK = 1024
N_NOISE = 6  # u: 1, v: 2, w: 2, p: 1

#: the parameter array of :func:`wind_step`, packed by :func:`wind_param_array`
PARAMS = PackedLayout("wind parameters", [
    ("ts", 1, "physics step T_s, s"),
    ("w20", 1, "Dryden: wind speed at 6 m (20 ft), m/s"),
    ("span", 1, "Dryden: wing span b, m"),
    ("vmin", 1, "Dryden: airspeed floor of the scales, m/s"),
    ("dryden_on", 1, "Dryden turbulence on (1) / off (0)"),
    ("steady", 3, "steady wind, NED m/s"),
    ("gust_on", 1, "discrete gust on / off"),
    ("gust_start", 1, "gust start, s"),
    ("gust_len", 3, "gust lengths d_i, m"),
    ("gust_amp", 3, "gust amplitudes A_i, NED m/s"),
    ("gust_vmin", 1, "floor of the speed the gust distance integrates, m/s"),
    ("md_on", 1, "disturbance moment M_d(t) on / off"),
    ("md_bias", 3, "M_d bias, FRD N m"),
    ("md_amp", 3, "M_d amplitude, FRD N m"),
    ("md_freq", 3, "M_d frequency, Hz"),
    ("cu_on", 1, "coefficient uncertainty on / off"),
    ("cu_amp", 1, "coefficient uncertainty amplitude (scale 1 +- amp)"),
    ("cu_freq", 1, "coefficient uncertainty frequency, Hz"),
])
P_TS: Final = PARAMS.offset("ts")
P_W20: Final = PARAMS.offset("w20")
P_SPAN: Final = PARAMS.offset("span")
P_VMIN: Final = PARAMS.offset("vmin")
P_DRY_ON: Final = PARAMS.offset("dryden_on")
P_STEADY: Final = PARAMS.offset("steady")
P_GUST_ON: Final = PARAMS.offset("gust_on")
P_GUST_START: Final = PARAMS.offset("gust_start")
P_GUST_LEN: Final = PARAMS.offset("gust_len")
P_GUST_AMP: Final = PARAMS.offset("gust_amp")
P_GUST_VMIN: Final = PARAMS.offset("gust_vmin")
P_MD_ON: Final = PARAMS.offset("md_on")
P_MD_BIAS: Final = PARAMS.offset("md_bias")
P_MD_AMP: Final = PARAMS.offset("md_amp")
P_MD_FREQ: Final = PARAMS.offset("md_freq")
P_CU_ON: Final = PARAMS.offset("cu_on")
P_CU_AMP: Final = PARAMS.offset("cu_amp")
P_CU_FREQ: Final = PARAMS.offset("cu_freq")
N_PARAMS: Final = PARAMS.size

#: the filter state :func:`wind_step` carries from step to step
STATE = PackedLayout("wind state", [
    ("u", 1, "Dryden u: unit-variance AR(1) state"),
    ("v1", 1, "Dryden v: second-order state 1"),
    ("v2", 1, "Dryden v: second-order state 2"),
    ("w1", 1, "Dryden w: second-order state 1"),
    ("w2", 1, "Dryden w: second-order state 2"),
    ("p", 1, "Dryden p: unit-variance AR(1) state"),
    ("w_prev", 1, "previous w gust (the q filter's input), m/s"),
    ("q_prev", 1, "previous q filter output"),
    ("v_prev", 1, "previous v gust (the r filter's input), m/s"),
    ("r_prev", 1, "previous r filter output"),
    ("gust_x", 1, "distance flown since the gust started, m"),
    ("t_last", 1, "time of the last step, s"),
    ("started", 1, "1 after the first step"),
])
S_U: Final = STATE.offset("u")
S_V1: Final = STATE.offset("v1")
S_V2: Final = STATE.offset("v2")
S_W1: Final = STATE.offset("w1")
S_W2: Final = STATE.offset("w2")
S_P: Final = STATE.offset("p")
S_WPREV: Final = STATE.offset("w_prev")
S_QPREV: Final = STATE.offset("q_prev")
S_VPREV: Final = STATE.offset("v_prev")
S_RPREV: Final = STATE.offset("r_prev")
S_GUST_X: Final = STATE.offset("gust_x")
S_T_LAST: Final = STATE.offset("t_last")
S_STARTED: Final = STATE.offset("started")
N_WIND_STATE: Final = STATE.size

#: status codes of the kernel
OK, BAD_INPUT, TIME_BACKWARDS = 0, 1, 2


@njit(cache=True)
def low_altitude_scales(height_agl_m: float, wind_at_6m_m_s: float) -> tuple[float, ...]:
    """MIL-F-8785C low-altitude (L_u, L_v, L_w) metres and (sigma_u, sigma_v, sigma_w) m/s.

    ``height_agl_m`` is clamped to [10 ft, 1000 ft] (module doc)."""
    h_ft = min(max(height_agl_m / FT_M, 10.0), 1000.0)
    den = 0.177 + 0.000823 * h_ft
    l_u = h_ft / den**1.2 * FT_M
    l_w = h_ft * FT_M
    sigma_w = 0.1 * wind_at_6m_m_s
    sigma_u = sigma_w / den**0.4
    return l_u, l_u, l_w, sigma_u, sigma_u, sigma_w


@njit(cache=True)
def _second_order_cov(delta: float) -> tuple[float, float, float]:
    """Integrals I_k = int_0^delta s^k e^(-2 s) ds, k = 0, 1, 2 (exact; series for small delta,
    where the closed forms cancel catastrophically)."""
    if delta < 1.0:
        i0 = 0.0
        i1 = 0.0
        i2 = 0.0
        term = 1.0  # (-2)^n / n!
        dp = delta  # delta^(n+1)
        for n in range(30):
            i0 += term * dp / (n + 1)
            i1 += term * dp * delta / (n + 2)
            i2 += term * dp * delta * delta / (n + 3)
            term *= -2.0 / (n + 1)
            dp *= delta
        return i0, i1, i2
    e = math.exp(-2.0 * delta)
    return (0.5 * (1.0 - e), 0.25 * (1.0 - e * (1.0 + 2.0 * delta)),
            0.25 * (1.0 - e * (1.0 + 2.0 * delta + 2.0 * delta * delta)))


@njit(cache=True)
def _lateral_step(z: F64, i1: int, i2: int, delta: float, n1: float, n2: float) -> None:
    """Exact step of the normalised (1 + sqrt3 tau s)/(1 + tau s)^2 chain, s = t / tau:
    z1' = -z1 + xi, z2' = z1 - z2 with unit white xi; stationary cov [[1/2, 1/4], [1/4, 1/4]]."""
    phi = math.exp(-delta)
    a0, a1, a2 = _second_order_cov(delta)
    l11 = math.sqrt(a0)
    l21 = a1 / l11
    l22 = math.sqrt(max(a2 - l21 * l21, 0.0))
    z1 = z[i1]
    z2 = z[i2]
    z[i1] = phi * z1 + l11 * n1
    z[i2] = phi * (delta * z1 + z2) + l21 * n1 + l22 * n2


@njit(cache=True)
def wind_step(state: F64, p: F64, noise: F64, k: int, time_us: int, airspeed_m_s: float,
              height_agl_m: float, ground_speed_m_s: float, out: F64) -> int:
    """One physics step. Pure function of (state, p, noise row k, inputs); writes ``out``
    (N_WIND,), the wind vector of :mod:`hitl_bridge.model.layout`, and updates ``state``
    (N_WIND_STATE,) in place. Returns OK, BAD_INPUT or TIME_BACKWARDS."""
    if not (math.isfinite(airspeed_m_s) and math.isfinite(height_agl_m)
            and math.isfinite(ground_speed_m_s)):
        return BAD_INPUT
    t_s = time_us * 1e-6
    started = state[S_STARTED] != 0.0
    if started and t_s < state[S_T_LAST]:
        return TIME_BACKWARDS
    ts = p[P_TS]

    # ---- discrete (1 - cos) gust over the distance flown
    for i in range(3):
        out[W_NED + i] = p[P_STEADY + i]
    if p[P_GUST_ON] != 0.0:
        start = p[P_GUST_START]
        if t_s >= start:
            t_prev = max(state[S_T_LAST], start) if started else t_s
            state[S_GUST_X] += max(ground_speed_m_s, p[P_GUST_VMIN]) * (t_s - t_prev)
            x = state[S_GUST_X]
            for i in range(3):
                d = p[P_GUST_LEN + i]
                a = p[P_GUST_AMP + i]
                out[W_NED + i] += a if x > d else 0.5 * a * (1.0 - math.cos(math.pi * x / d))

    # ---- Dryden
    if p[P_DRY_ON] != 0.0:
        v = max(airspeed_m_s, p[P_VMIN])
        b = p[P_SPAN]
        l_u, l_v, l_w, s_u, s_v, s_w = low_altitude_scales(height_agl_m, p[P_W20])
        # u and p: unit-variance AR(1), the exact sampled first-order Gauss-Markov process
        phi = math.exp(-ts * v / l_u)
        state[S_U] = phi * state[S_U] + math.sqrt(1.0 - phi * phi) * noise[k, 0]
        tau_p = 4.0 * b / (math.pi * v)
        phi = math.exp(-ts / tau_p)
        state[S_P] = phi * state[S_P] + math.sqrt(1.0 - phi * phi) * noise[k, 5]
        _lateral_step(state, S_V1, S_V2, ts * v / l_v, noise[k, 1], noise[k, 2])
        _lateral_step(state, S_W1, S_W2, ts * v / l_w, noise[k, 3], noise[k, 4])
        # y = sigma (sqrt3 z1 + (1 - sqrt3) z2) has variance sigma^2 (stationary cov above)
        r3 = math.sqrt(3.0)
        u_g = s_u * state[S_U]
        v_g = s_v * (r3 * state[S_V1] + (1.0 - r3) * state[S_V2])
        w_g = s_w * (r3 * state[S_W1] + (1.0 - r3) * state[S_W2])
        # sigma_p^2 = int_0^inf |H_p|^2 d omega with PSD pi = K^2 pi / (2 tau_p)
        k_p = s_w * math.sqrt(0.8 / v) * (math.pi / (4.0 * b)) ** (1.0 / 6.0) / l_w ** (1.0 / 3.0)
        p_g = k_p * math.sqrt(math.pi / (2.0 * tau_p)) * state[S_P]
        if not started:
            state[S_WPREV] = w_g
            state[S_VPREV] = v_g
        # Tustin of s / (1 + tau s): y_k (1 + c tau) + y_{k-1} (1 - c tau) = c (x_k - x_{k-1})
        c = 2.0 / ts
        tau_q = 4.0 * b / (math.pi * v)
        yq = (c * (w_g - state[S_WPREV]) - (1.0 - c * tau_q) * state[S_QPREV]) / (1.0 + c * tau_q)
        tau_r = 3.0 * b / (math.pi * v)
        yr = (c * (v_g - state[S_VPREV]) - (1.0 - c * tau_r) * state[S_RPREV]) / (1.0 + c * tau_r)
        state[S_WPREV] = w_g
        state[S_VPREV] = v_g
        state[S_QPREV] = yq
        state[S_RPREV] = yr
        out[W_TURB] = u_g
        out[W_TURB + 1] = v_g
        out[W_TURB + 2] = w_g
        out[W_TURB_RATE] = p_g
        out[W_TURB_RATE + 1] = -yq / v
        out[W_TURB_RATE + 2] = yr / v
    else:
        for i in range(W_TURB, W_TURB_RATE + 3):
            out[i] = 0.0

    # ---- paper's disturbance moment and coefficient uncertainty (Section 4.1)
    if p[P_MD_ON] != 0.0:
        for i in range(3):
            out[W_MOMENT + i] = p[P_MD_BIAS + i] + p[P_MD_AMP + i] * math.cos(
                2.0 * math.pi * p[P_MD_FREQ + i] * t_s)
    else:
        for i in range(3):
            out[W_MOMENT + i] = 0.0
    if p[P_CU_ON] != 0.0:
        out[W_SCALE] = 1.0 + p[P_CU_AMP] * math.sin(2.0 * math.pi * p[P_CU_FREQ] * t_s)
    else:
        out[W_SCALE] = 1.0

    state[S_T_LAST] = t_s
    state[S_STARTED] = 1.0
    return OK


def wind_param_array(params: Wind, physics_rate_hz: int) -> F64:
    """Flat parameter array (N_PARAMS,) of :func:`wind_step` from the schema."""
    p = np.zeros(N_PARAMS)
    d, g = params.dryden, params.gust
    md, cu = params.disturbance_moment, params.coefficient_uncertainty
    p[P_TS] = 1.0 / physics_rate_hz
    p[P_W20] = d.wind_speed_at_6m_m_s
    p[P_SPAN] = d.span_m
    p[P_VMIN] = d.min_airspeed_m_s
    p[P_DRY_ON] = float(d.enabled)
    p[P_STEADY:P_STEADY + 3] = params.steady_ned_m_s
    p[P_GUST_ON] = float(g.enabled)
    p[P_GUST_START] = g.start_s
    p[P_GUST_LEN:P_GUST_LEN + 3] = g.length_m
    p[P_GUST_AMP:P_GUST_AMP + 3] = g.amplitude_m_s
    p[P_GUST_VMIN] = g.min_speed_m_s
    p[P_MD_ON] = float(md.enabled)
    p[P_MD_BIAS:P_MD_BIAS + 3] = md.bias_nm
    p[P_MD_AMP:P_MD_AMP + 3] = md.amplitude_nm
    p[P_MD_FREQ:P_MD_FREQ + 3] = md.frequency_hz
    p[P_CU_ON] = float(cu.enabled)
    p[P_CU_AMP] = cu.amplitude
    p[P_CU_FREQ] = cu.frequency_hz
    return p


class WindModel:
    """Stateful shell around :func:`wind_step`: owns the filter state, the time of the last
    step and the injected random generator (noise drawn in blocks of 1024 steps).

    ``step`` returns one preallocated array (13,) (layout in the module doc) that the next call
    overwrites: copy it to keep it.
    """

    def __init__(self, params: Wind, physics_rate_hz: int, rng: np.random.Generator):
        if physics_rate_hz <= 0:
            raise ValueError(f"physics_rate_hz must be positive, got {physics_rate_hz}")
        for axis, d in enumerate(params.gust.length_m):
            if not d > 0.0:
                raise ValueError(f"gust.length_m[{axis}] must be positive, got {d}")
        self.params = params
        self.physics_rate_hz = physics_rate_hz
        self._p = wind_param_array(params, physics_rate_hz)
        self._rng = rng
        self._state = np.zeros(N_WIND_STATE)
        self._out = np.zeros(N_WIND)
        self._noise = np.zeros((NOISE_BLOCK, N_NOISE))
        self._k = NOISE_BLOCK
        self.reset()

    def reset(self) -> None:
        """Zero the gust distance and time; draw the Dryden states from their stationary law."""
        self._state[:] = 0.0
        self._k = NOISE_BLOCK
        if self.params.dryden.enabled:
            n = self._rng.standard_normal(6)
            self._state[S_U] = n[0]
            self._state[S_P] = n[1]
            # cov [[1/2, 1/4], [1/4, 1/4]] = L L^T, L = [[1, 0], [1/2, 1/2]] / sqrt2
            r = 1.0 / math.sqrt(2.0)
            self._state[S_V1] = r * n[2]
            self._state[S_V2] = 0.5 * r * (n[2] + n[3])
            self._state[S_W1] = r * n[4]
            self._state[S_W2] = 0.5 * r * (n[4] + n[5])

    def step(self, time_us: int, airspeed_m_s: float, height_agl_m: float,
             ground_speed_m_s: float) -> F64:
        """Advance to ``time_us`` (integer µs of sim time, non-decreasing) and return the (13,)
        output. ``airspeed_m_s`` is the true airspeed (floored for the filters), ``height_agl_m``
        the height above ground, ``ground_speed_m_s`` the speed that converts the gust's length
        into time.

        Raises ValueError on a non-finite input or on time going backwards (call reset()).
        """
        if self._k == NOISE_BLOCK:
            if self.params.dryden.enabled:
                self._noise = self._rng.standard_normal((NOISE_BLOCK, N_NOISE))
            self._k = 0
        status = wind_step(self._state, self._p, self._noise, self._k, time_us, airspeed_m_s,
                           height_agl_m, ground_speed_m_s, self._out)
        if status != OK:
            self.raise_status(status, time_us, airspeed_m_s, height_agl_m, ground_speed_m_s)
        self._k += 1
        return self._out

    def kernel_step_args(self) -> tuple[F64, F64, F64, int, F64]:
        """For a caller that runs :func:`wind_step` inside its own compiled step (the plant's):
        ``(state, p, noise, k, out)`` of the next step, a new noise block drawn first when
        one is due, exactly as :meth:`step` does; call :meth:`advance` after a step that
        returned OK."""
        if self._k == NOISE_BLOCK:
            if self.params.dryden.enabled:
                self._noise = self._rng.standard_normal((NOISE_BLOCK, N_NOISE))
            self._k = 0
        return self._state, self._p, self._noise, self._k, self._out

    def advance(self) -> None:
        """The noise row of :meth:`kernel_step_args` was used."""
        self._k += 1

    def raise_status(self, status: int, time_us: int, airspeed_m_s: float,
                     height_agl_m: float, ground_speed_m_s: float) -> None:
        """Raise the ValueError :meth:`step` raises for a :func:`wind_step` status."""
        if status == BAD_INPUT:
            raise ValueError(f"WindModel.step: non-finite input airspeed={airspeed_m_s!r}, "
                             f"height={height_agl_m!r}, ground speed={ground_speed_m_s!r}")
        raise ValueError(f"WindModel.step: time went backwards to {time_us} us "
                         f"(last {self._state[S_T_LAST]:.6f} s); call reset() first")


__doc__ = f"{__doc__}\n{PARAMS.table()}\n\n{STATE.table()}\n"
