"""The attitude-controller role: one protocol, one input record, one registry, one config kind.

Adding a controller takes ONE class and ONE YAML file::

    @dataclass(frozen=True, kw_only=True)
    class MyGains:                      # strict schema of the YAML's ``gains:``
        kp: float = num(gt=0)

    @register_controller("my-law")      # the YAML's ``type:``
    class MyLaw:
        Gains = MyGains
        def __init__(self, gains: MyGains, inertia_J: NDArray, dt_s: float) -> None: ...
        def reset(self, theta_rad, omega_frd_rad_s) -> None: ...
        def step(self, inp: AttitudeInput) -> NDArray: ...   # (3,) moment command, N m, FRD

    # configs/controllers/my_law.yaml:  kind: controller / type: my-law / gains: {kp: 3}

The built-in controllers' modules are imported on demand; a controller defined elsewhere must
be imported (so that its decorator runs) before its YAML is loaded.

Kinematics (MODEL.md eqs. 10-12). With W = R2^-1 (omega = W Theta_dot, non-singular at every
attitude) and W-dot, a desired Euler acceleration ``u`` (the converted input) corresponds to

    M_c = J (W u + W-dot Theta_dot) + omega x J omega          (compensated, the default)
    M_c = J W u                                                (the paper's u = R2 J^-1 M)

because Theta-ddot = R2-dot omega + R2 J^-1 (-omega x J omega + M) and R2^-1 R2-dot omega =
-W-dot Theta_dot. Compensated, the lumped disturbance d is R2 J^-1 (M_a + M_d) only; in the
paper's form d also carries R2-dot omega and the gyroscopic term.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass, is_dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol, TypeVar, runtime_checkable

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from hitl_bridge.core import config
from hitl_bridge.core.config import ConfigError, Invalid, register_kind

F64 = NDArray[np.float64]

#: |cos(pitch)| below this is refused: Theta_dot = R2 omega is singular at pitch = +-90 deg.
COS_PITCH_MIN = 1e-3

# Status codes returned by the step kernels; the shells turn them into AttitudeInputError.
STATUS_OK, STATUS_NONFINITE, STATUS_SHAPE, STATUS_SINGULAR, STATUS_DT = 0, 1, 2, 3, 4
_STATUS_TEXT = {
    STATUS_NONFINITE: "a non-finite (NaN or inf) input",
    STATUS_SHAPE: "an input array that is not of shape (3,)",
    STATUS_SINGULAR: f"pitch within acos({COS_PITCH_MIN:g}) of +-90 deg (Euler singularity)",
    STATUS_DT: "dt_s that is not finite and > 0",
}


class AttitudeInputError(ValueError):
    """The controller refused an input (NaN/inf, wrong shape, Euler singularity, bad dt).

    Its state is left as it was before the call, so the caller may hold its last command.
    """


class AttitudeInput(NamedTuple):
    """What an attitude controller gets each step (immutable; built every control tick, so a
    NamedTuple: 1.5 us against the frozen dataclass's 3.1 us on a loaded 2-core machine, the
    same fields, defaults and keywords).

    theta_rad: (3,) Euler angles [roll, pitch, yaw] (ZYX, FRD w.r.t. NED), rad.
    omega_frd_rad_s: (3,) body rates (FRD), rad/s.
    theta_d_rad: (3,) desired Euler angles, rad.
    dt_s: time since the previous step, s.
    moment_aero_hat_frd_n_m: (3,) estimate of the aerodynamic moment M_a (FRD), N m, or None
        (0); used by NDI.
    saturated: the allocator could not produce the previous command (anti-windup).
    moment_shortfall_frd_n_m: (3,) what the allocator achieved minus what was commanded at the
        previous step, N m, FRD (B u - M_c), or None. An observer that integrates the control
        input must integrate the input the vehicle actually received: fed the commanded one
        while the surfaces saturate, it takes the shortfall for a disturbance and its estimate
        winds up (in FW, where the surfaces saturate often, this diverged).
    All arrays float64.
    """

    theta_rad: F64
    omega_frd_rad_s: F64
    theta_d_rad: F64
    dt_s: float
    moment_aero_hat_frd_n_m: F64 | None = None
    saturated: bool = False
    moment_shortfall_frd_n_m: F64 | None = None


@runtime_checkable
class AttitudeController(Protocol):
    """One lifecycle: ``reset`` then ``step`` at the control rate."""

    def reset(self, theta_rad: F64, omega_frd_rad_s: F64) -> None:
        """Restart all internal state at attitude ``theta_rad`` (3,) and rates (3,) rad/s."""
        ...

    def step(self, inp: AttitudeInput) -> F64:
        """(3,) moment command M_c, N m, FRD. Raises :class:`AttitudeInputError`."""
        ...


def raise_status(name: str, status: int) -> None:
    """Raise :class:`AttitudeInputError` for a non-zero kernel status."""
    if status != STATUS_OK:
        raise AttitudeInputError(f"{name}: refused {_STATUS_TEXT.get(status, str(status))}")


# --------------------------------------------------------------------------- kinematics kernels
@njit(cache=True)
def check_inputs(theta: F64, omega: F64, theta_d: F64, extra: F64, dt: float) -> int:
    """Status of one step's inputs (shapes (3,), finite, not singular, dt > 0)."""
    if theta.shape[0] != 3 or omega.shape[0] != 3 or theta_d.shape[0] != 3 \
            or extra.shape[0] != 3:
        return STATUS_SHAPE
    if not (math.isfinite(dt) and dt > 0.0):
        return STATUS_DT
    for i in range(3):
        if not (math.isfinite(theta[i]) and math.isfinite(omega[i])
                and math.isfinite(theta_d[i]) and math.isfinite(extra[i])):
            return STATUS_NONFINITE
    if abs(math.cos(theta[1])) < COS_PITCH_MIN:
        return STATUS_SINGULAR
    return STATUS_OK


@njit(cache=True)
def euler_rates(theta: F64, omega: F64, out: F64) -> None:
    """Theta_dot = R2(Theta) omega (eq. 10) into ``out`` (3,) rad/s."""
    sphi, cphi = math.sin(theta[0]), math.cos(theta[0])
    cth, tth = math.cos(theta[1]), math.tan(theta[1])
    p, q, r = omega[0], omega[1], omega[2]
    out[0] = p + sphi * tth * q + cphi * tth * r
    out[1] = cphi * q - sphi * r
    out[2] = (sphi * q + cphi * r) / cth


@njit(cache=True)
def moment_from_euler_accel(theta: F64, theta_dot: F64, omega: F64, u: F64, J: F64,
                            compensate: bool, out: F64) -> None:
    """Moment command (3,) N m FRD that makes Theta-ddot = u (rad/s^2) (see module doc)."""
    sphi, cphi = math.sin(theta[0]), math.cos(theta[0])
    sth, cth = math.sin(theta[1]), math.cos(theta[1])
    # a = W u (+ W-dot Theta_dot): the desired body angular acceleration, rad/s^2
    a0 = u[0] - sth * u[2]
    a1 = cphi * u[1] + sphi * cth * u[2]
    a2 = -sphi * u[1] + cphi * cth * u[2]
    if compensate:
        pd, td = theta_dot[0], theta_dot[1]
        yd = theta_dot[2]
        a0 += -cth * td * yd
        a1 += -sphi * pd * td + (cphi * cth * pd - sphi * sth * td) * yd
        a2 += -cphi * pd * td + (-sphi * cth * pd - cphi * sth * td) * yd
    for i in range(3):
        out[i] = J[i, 0] * a0 + J[i, 1] * a1 + J[i, 2] * a2
    if compensate:
        h0 = J[0, 0] * omega[0] + J[0, 1] * omega[1] + J[0, 2] * omega[2]
        h1 = J[1, 0] * omega[0] + J[1, 1] * omega[1] + J[1, 2] * omega[2]
        h2 = J[2, 0] * omega[0] + J[2, 1] * omega[1] + J[2, 2] * omega[2]
        out[0] += omega[1] * h2 - omega[2] * h1
        out[1] += omega[2] * h0 - omega[0] * h2
        out[2] += omega[0] * h1 - omega[1] * h0


@njit(cache=True)
def add_moment_shortfall(theta: F64, dm: F64, J_inv: F64, u: F64) -> bool:
    """u += R2(Θ) J^-1 dm: the converted-input change (rad/s^2) that a moment change ``dm``
    (3,) N m FRD makes, exact because M_c is affine in u at a given state (eq. 12). Returns
    False (and leaves ``u`` alone) when an input is not finite or the attitude is singular."""
    for i in range(3):
        if not (math.isfinite(theta[i]) and math.isfinite(dm[i])):
            return False
    cth = math.cos(theta[1])
    if abs(cth) < COS_PITCH_MIN:
        return False
    a0 = J_inv[0, 0] * dm[0] + J_inv[0, 1] * dm[1] + J_inv[0, 2] * dm[2]
    a1 = J_inv[1, 0] * dm[0] + J_inv[1, 1] * dm[1] + J_inv[1, 2] * dm[2]
    a2 = J_inv[2, 0] * dm[0] + J_inv[2, 1] * dm[1] + J_inv[2, 2] * dm[2]
    sphi, cphi = math.sin(theta[0]), math.cos(theta[0])
    tth = math.tan(theta[1])
    u[0] += a0 + sphi * tth * a1 + cphi * tth * a2
    u[1] += cphi * a1 - sphi * a2
    u[2] += (sphi * a1 + cphi * a2) / cth
    return True


# --------------------------------------------------------------------------- registry
C = TypeVar("C")
_CONTROLLERS: dict[str, type[Any]] = {}
#: Modules of the built-in controllers, imported when the registry is first consulted.
BUILTIN_CONTROLLER_MODULES: tuple[str, ...] = (
    "hitl_bridge.autopilot.attitude.fxtismc",
    "hitl_bridge.autopilot.attitude.ndi",
    "hitl_bridge.autopilot.attitude.ntsmc",
)


def register_controller(name: str) -> Callable[[type[C]], type[C]]:
    """Class decorator: YAML ``type: name`` builds this class; ``cls.Gains`` is its schema."""

    def deco(cls: type[C]) -> type[C]:
        gains = getattr(cls, "Gains", None)
        if not (isinstance(gains, type) and is_dataclass(gains)):
            raise TypeError(f"controller {name!r}: class attribute Gains must be a dataclass")
        if name in _CONTROLLERS and _CONTROLLERS[name] is not cls:
            raise ValueError(f"controller type {name!r} registered twice")
        _CONTROLLERS[name] = cls
        return cls

    return deco


def known_controllers() -> dict[str, type[Any]]:
    """Registered controller classes by YAML ``type``."""
    for mod in BUILTIN_CONTROLLER_MODULES:
        importlib.import_module(mod)
    return dict(_CONTROLLERS)


@register_kind("controller")
@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """``kind: controller``: ``type`` picks the class, ``gains`` is checked against its
    ``Gains`` dataclass as strictly as any config (unknown or missing key -> error). After
    loading, ``gains`` is an instance of that dataclass."""

    type: str
    gains: Any

    def __post_init__(self) -> None:
        classes = known_controllers()
        if self.type not in classes:
            raise Invalid("type", "one of " + ", ".join(repr(k) for k in sorted(classes)),
                          self.type)
        gcls = classes[self.type].Gains
        if isinstance(self.gains, gcls):
            return
        try:
            built = config.from_dict(gcls, self.gains, "", "gains")
        except ConfigError as exc:
            raise Invalid(exc.key, exc.expected, exc.got) from None
        object.__setattr__(self, "gains", built)


def check_inertia(inertia_J: ArrayLike) -> F64:
    """(3, 3) float64 copy of a symmetric positive-definite inertia (kg m^2), else ValueError."""
    J = np.array(inertia_J, dtype=np.float64)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise ValueError(f"inertia_J must be a finite (3, 3) matrix, got shape {J.shape}")
    if not np.allclose(J, J.T, rtol=0.0, atol=1e-12 * float(np.abs(J).max())):
        raise ValueError("inertia_J must be symmetric")
    if np.linalg.eigvalsh(J)[0] <= 0.0:
        raise ValueError("inertia_J must be positive definite")
    return np.ascontiguousarray(J)


def check_dt(dt_s: float) -> float:
    """``dt_s`` as a float if finite and > 0, else ValueError."""
    if not (math.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s!r}")
    return float(dt_s)


def make_controller(path_or_cfg: str | Path | ControllerConfig, inertia_J: ArrayLike,
                    dt_s: float) -> AttitudeController:
    """Build the controller a ``kind: controller`` YAML file (or loaded config) describes.

    ``inertia_J``: (3, 3) body inertia (FRD) kg m^2; ``dt_s``: nominal control step, s (checked
    against each TD's h0 >= h). Raises :class:`~hitl_bridge.core.config.ConfigError` for a bad file,
    ``ValueError`` for a bad inertia, dt or gain/dt combination.
    """
    cfg = (path_or_cfg if isinstance(path_or_cfg, ControllerConfig)
           else config.load(path_or_cfg, ControllerConfig))
    cls = known_controllers()[cfg.type]
    ctrl: AttitudeController = cls(cfg.gains, check_inertia(inertia_J), check_dt(dt_s))
    return ctrl
