"""PX4 output channels (HIL_ACTUATOR_CONTROLS.controls[16]) <-> plant actuator inputs.

The channel map is configuration (``kind: outputs``, e.g. ``configs/outputs/standard_vtol.yaml``):
PX4 airframes order their outputs differently and the function of a channel is a PX4 parameter
(``PWM_MAIN_FUNCn`` / ``HIL_ACT_FUNCn``), so nothing here hard-codes an order.

Per channel: its input range (``motor`` 0..1, ``servo`` -1..1, PX4's normalised outputs), a
reversal, and for servos the scaling to radians: ``delta_rad = sign * u * max_deflection``
with ``max_deflection`` from the map or, by default, the vehicle's
``surfaces.<actuator>.max_deflection_deg``. ``sign = -1`` if ``reversed``.

Bad values policy (:meth:`ChannelMap.decode_actuators`): a value outside its input range is
clamped to it; NaN or +-inf is replaced by that channel's last valid (clamped) value, 0 before
any; each case is counted in :class:`OutputCounters` and logged once per channel. While
disarmed every plant input is 0 (PX4 sends zeros then; a stray value is not flown).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.config import Invalid, num, register_kind
from hitl_bridge.core.measurements import (
    ACTUATOR_NAMES,
    F64,
    N_ACTUATORS,
    ActuatorInputs,
)
from hitl_bridge.core.params import VehicleParams

log = logging.getLogger(__name__)

N_CONTROLS = 16

ActuatorName = Literal[
    "lift_1", "lift_2", "lift_3", "lift_4", "pusher", "aileron", "ruddervator_right",
    "ruddervator_left",
]

_INPUT_RANGE = {"motor": (0.0, 1.0), "servo": (-1.0, 1.0)}
_SURFACES = ("aileron", "ruddervator_right", "ruddervator_left")
#: flags of :func:`decode_kernel`, per plant input
_NONFINITE, _CLAMPED = 1, 2
#: encode: a mapped value may exceed its channel's range by this much (float rounding)
_ENCODE_TOL = 1e-9


# The kernels run on every HIL_ACTUATOR_CONTROLS (numpy on 8 values cost ~7 us a call). They
# clip as np.clip does (np.maximum, then np.minimum): the results are the same bit for bit.
@njit(cache=True)
def decode_kernel(controls: F64, src: NDArray[np.intp], lo: F64, hi: F64, gain: F64,
                  last: F64, out: F64, flags: NDArray[np.int64]) -> int:
    """Plant inputs ``out`` (8,) from PX4 ``controls`` (16,): a non-finite value takes
    ``last`` (8,), the last valid clamped control, then each is clamped to [lo, hi] and scaled
    by ``gain``; ``last`` is updated in place. ``flags`` (8,) gets _NONFINITE / _CLAMPED per
    input. Returns the number of flagged inputs."""
    n_flagged = 0
    for k in range(src.shape[0]):
        x = controls[src[k]]
        f = 0
        if not math.isfinite(x):
            x = last[k]
            f = _NONFINITE
        y = x if x >= lo[k] else lo[k]
        y = y if y <= hi[k] else hi[k]
        if y != x:
            f |= _CLAMPED
        flags[k] = f
        if f != 0:
            n_flagged += 1
        last[k] = y
        out[k] = gain[k] * y
    return n_flagged


@njit(cache=True)
def encode_kernel(values: F64, src: NDArray[np.intp], lo: F64, hi: F64, gain: F64,
                  out: F64) -> int:
    """PX4 ``out`` (16,) from plant inputs ``values`` (8,): values / gain clamped to
    [lo, hi] at ``src``, 0 elsewhere. Returns -1 if done, -2 if a value is not finite (``out``
    untouched), else the index of the first input that maps outside its range by more than
    _ENCODE_TOL."""
    n = src.shape[0]
    for k in range(n):
        if not math.isfinite(values[k]):
            return -2
    for k in range(n):
        u = values[k] / gain[k]
        if u < lo[k] - _ENCODE_TOL or u > hi[k] + _ENCODE_TOL:
            return k
    out[:] = 0.0
    for k in range(n):
        u = values[k] / gain[k]
        y = u if u >= lo[k] else lo[k]
        out[src[k]] = y if y <= hi[k] else hi[k]
    return -1


@dataclass(frozen=True, kw_only=True)
class OutputChannel:
    """One PX4 output channel: ``control`` is the index in controls[16] (PX4 output i+1)."""

    control: int = num(ge=0, le=N_CONTROLS - 1)
    actuator: ActuatorName
    input: Literal["motor", "servo"]
    reversed: bool = False
    #: servo full-scale deflection; None = the vehicle's surfaces.<actuator>.max_deflection_deg
    max_deflection_deg: float | None = num(None, gt=0, le=60)

    def validate(self) -> None:
        is_surface = self.actuator in _SURFACES
        if is_surface != (self.input == "servo"):
            raise Invalid("input", f"{'servo' if is_surface else 'motor'} for {self.actuator}",
                          self.input)
        if self.input == "motor" and self.reversed:
            # a non-reversible motor has no sign to flip (PX4: 0..1 only)
            raise Invalid("reversed", "false on a motor channel", self.reversed)
        if self.input == "motor" and self.max_deflection_deg is not None:
            raise Invalid("max_deflection_deg", "no deflection on a motor channel",
                          self.max_deflection_deg)


@register_kind("outputs")
@dataclass(frozen=True, kw_only=True)
class OutputMapConfig:
    """Which PX4 output drives which plant input; every plant input exactly once."""

    name: str
    channels: tuple[OutputChannel, ...]

    def validate(self) -> None:
        controls = [c.control for c in self.channels]
        dup = sorted({c for c in controls if controls.count(c) > 1})
        if dup:
            raise Invalid("channels", "each control index at most once", f"control {dup[0]} twice")
        names = [c.actuator for c in self.channels]
        missing = [n for n in ACTUATOR_NAMES if n not in names]
        twice = sorted({n for n in names if names.count(n) > 1})
        if missing or twice:
            raise Invalid("channels", "each plant actuator exactly once",
                          f"missing {missing}" if missing else f"{twice[0]} twice")


@dataclass(slots=True)
class OutputCounters:
    """Bad channel values seen by :meth:`ChannelMap.decode_actuators` (per PX4 channel index)."""

    clamped: int = 0
    nonfinite: int = 0
    clamped_by_control: list[int] = field(default_factory=lambda: [0] * N_CONTROLS)
    nonfinite_by_control: list[int] = field(default_factory=lambda: [0] * N_CONTROLS)


class ChannelMap:
    """The runtime map built from an :class:`OutputMapConfig` and the vehicle (for servo
    scaling). Stateful only in the last valid value per channel and the counters."""

    def __init__(self, config: OutputMapConfig, vehicle: VehicleParams | None = None) -> None:
        self.config = config
        by_actuator = {c.actuator: c for c in config.channels}
        self.src = np.zeros(N_ACTUATORS, dtype=np.intp)  # controls index of each plant input
        self.lo = np.zeros(N_ACTUATORS)
        self.hi = np.zeros(N_ACTUATORS)
        #: plant input = gain * control (motor: 1; servo: +-max deflection in rad)
        self.gain = np.ones(N_ACTUATORS)
        for k, name in enumerate(ACTUATOR_NAMES):
            ch = by_actuator[name]  # type: ignore[index]  # Literal keys, checked by validate()
            self.src[k] = ch.control
            self.lo[k], self.hi[k] = _INPUT_RANGE[ch.input]
            if ch.input == "servo":
                deg = ch.max_deflection_deg
                if deg is None:
                    if vehicle is None:
                        raise ValueError(f"output map {config.name!r}: {name} takes its "
                                         "max_deflection_deg from the vehicle: pass one")
                    deg = getattr(vehicle.surfaces, name).max_deflection_deg
                self.gain[k] = np.radians(deg) * (-1.0 if ch.reversed else 1.0)
        self.counters = OutputCounters()
        self._last = np.zeros(N_ACTUATORS)  # last valid (clamped) control per plant input
        self._flags = np.zeros(N_ACTUATORS, dtype=np.int64)
        self._warned: set[tuple[str, int]] = set()

    def reset(self) -> None:
        """Forget the held values (a new autopilot connection)."""
        self._last[:] = 0.0

    def _warn_once(self, what: str, control: int, value: float) -> None:
        if (what, control) not in self._warned:
            self._warned.add((what, control))
            log.warning("output map %s: controls[%d] = %r %s (counted; logged once)",
                        self.config.name, control, value, what)

    def decode_actuators(self, controls: Sequence[float] | F64, armed: bool) -> ActuatorInputs:
        """controls (16,) PX4 normalised outputs -> :class:`ActuatorInputs` (throttles 0..1,
        deflections rad). Applies the bad-value policy of the module doc; never raises for
        bad values, raises ``ValueError`` if ``controls`` does not have 16 entries."""
        if type(controls) is np.ndarray and controls.dtype == np.float64:
            c = controls
        else:
            c = np.asarray(controls, dtype=np.float64)
        if c.shape != (N_CONTROLS,):
            raise ValueError(f"expected {N_CONTROLS} controls, got shape {c.shape}")
        if not armed:
            self._last[:] = 0.0
            return ActuatorInputs.zeros()
        out = np.empty(N_ACTUATORS)
        if decode_kernel(c, self.src, self.lo, self.hi, self.gain, self._last, out,
                         self._flags):
            flags = self._flags
            for k in np.flatnonzero(flags & _NONFINITE):
                ctl = int(self.src[k])
                self.counters.nonfinite += 1
                self.counters.nonfinite_by_control[ctl] += 1
                self._warn_once("is not finite: holding the last valid value", ctl,
                                float(c[ctl]))
            for k in np.flatnonzero(flags & _CLAMPED):
                ctl = int(self.src[k])
                self.counters.clamped += 1
                self.counters.clamped_by_control[ctl] += 1
                # (a held value is the last clamped one: only a finite value is clamped)
                self._warn_once("is out of range: clamped", ctl, float(c[ctl]))
        return ActuatorInputs(out)

    def encode_actuators(self, inputs: ActuatorInputs) -> F64:
        """Inverse map for the stand-in autopilot: plant inputs -> controls (16,), unmapped
        channels 0. Raises ``ValueError`` if an input is not finite or maps outside its
        channel's range (beyond float rounding)."""
        v = inputs.values
        if not (type(v) is np.ndarray and v.dtype == np.float64):
            v = np.asarray(v, dtype=np.float64)
        controls = np.empty(N_CONTROLS)
        status = -2 if v.shape != (N_ACTUATORS,) else encode_kernel(
            v, self.src, self.lo, self.hi, self.gain, controls)
        if status == -2:
            raise ValueError(f"actuator inputs must be {N_ACTUATORS} finite values, got {v!r}")
        if status >= 0:
            k = status
            u = float(v[k]) / float(self.gain[k])
            raise ValueError(f"actuator input {ACTUATOR_NAMES[k]} = {v[k]!r} maps to control "
                             f"{u:.6g}, outside [{self.lo[k]:g}, {self.hi[k]:g}]")
        return controls
