"""Battery and powertrain: what the rotors cost, so endurance and voltage sag are visible.

Each motor is a DC motor (KV, winding resistance R, no-load current i0) driving its propeller:
the shaft torque Q = c_M ϖ² needs the current I = Q / K_t + i0 (K_t = 1 / K_v in SI) at the
voltage V = ϖ / K_v + I R. The ESC draws P = V I / η from the pack. The pack is ``cells`` LiPo
cells in series: open-circuit voltage from the state of charge (a tabulated LiPo discharge
curve), an internal resistance that makes the terminal voltage sag under load, and coulomb
counting for the charge used.

What is left out (stated so nobody relies on it): the pack voltage does not limit the motors'
top speed (k_m is fixed), there is no thermal model, and the curve is one cell type's.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hitl_bridge.core.packed import PackedLayout
from hitl_bridge.core.params import BatteryParams, Powertrain

F64 = NDArray[np.float64]

#: LiPo cell open-circuit voltage (V) at state of charge 0, 0.05, ..., 1.0. A typical 1C
#: discharge curve of a LiCoO2 pouch cell, read off manufacturers' datasheets.
_LIPO_OCV_V = np.array(
    [3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84, 3.85, 3.87, 3.91, 3.95,
     3.98, 4.02, 4.08, 4.11, 4.15, 4.20]
)


@njit(cache=True)
def motor_electrical_power_w(omega_rad_s: float, torque_n_m: float, kv_rad_s_per_v: float,
                             r_ohm: float, i0_a: float) -> float:
    """Electrical input power of one motor at shaft speed ``omega`` and load ``torque``."""
    if omega_rad_s <= 0.0:
        return 0.0
    current = abs(torque_n_m) * kv_rad_s_per_v + i0_a
    voltage = omega_rad_s / kv_rad_s_per_v + current * r_ohm
    return voltage * current


@njit(cache=True)
def motors_power_w(omega_rad_s: F64, c_m: F64, kv_rad_s_per_v: float, r_ohm: float,
                   i0_a: float) -> float:
    """Summed electrical input power of motors at speeds ``omega`` (n,) rad/s whose shaft
    torques are ``c_m * omega^2`` (c_m (n,) N m/(rad/s)^2)."""
    total = 0.0
    for i in range(omega_rad_s.shape[0]):
        w = omega_rad_s[i]
        total += motor_electrical_power_w(w, c_m[i] * w * w, kv_rad_s_per_v, r_ohm, i0_a)
    return total


@njit(cache=True)
def open_circuit_voltage(soc: float, table: F64) -> float:
    s = min(max(soc, 0.0), 1.0) * (table.shape[0] - 1)
    i = min(int(math.floor(s)), table.shape[0] - 2)
    f = s - i
    return float(table[i] * (1.0 - f) + table[i + 1] * f)


#: layout of :class:`Battery`'s parameter vector and state vector (one compiled call a tick)
_PARAMS = PackedLayout("battery parameters", [
    ("kv", 1, "motor K_v"), ("r", 1, "motor resistance, ohm"), ("i0", 1, "no-load current, A"),
    ("eff", 1, "ESC efficiency"), ("base", 1, "base load, W"), ("cells", 1, "cells in series"),
    ("capacity", 1, "capacity, mAh"), ("rint", 1, "internal resistance, ohm"),
])
_B_KV = _PARAMS.offset("kv")
_B_R = _PARAMS.offset("r")
_B_I0 = _PARAMS.offset("i0")
_B_EFF = _PARAMS.offset("eff")
_B_BASE = _PARAMS.offset("base")
_B_CELLS = _PARAMS.offset("cells")
_B_CAPACITY = _PARAMS.offset("capacity")
_B_RINT = _PARAMS.offset("rint")
_B_N = _PARAMS.size
_STATE = PackedLayout("battery state", [
    ("v", 1, "terminal voltage, V"), ("i", 1, "current, A"), ("p", 1, "power, W"),
    ("mah", 1, "charge drawn, mAh"),
])
_S_V = _STATE.offset("v")
_S_I = _STATE.offset("i")
_S_P = _STATE.offset("p")
_S_MAH = _STATE.offset("mah")
_S_N = _STATE.size


@njit(cache=True)
def _terminal_voltage(consumed_mah: float, current_a: float, pb: F64, table: F64) -> float:
    soc = max(0.0, 1.0 - consumed_mah / pb[_B_CAPACITY])
    ocv = pb[_B_CELLS] * open_circuit_voltage(soc, table)
    return float(max(ocv - current_a * pb[_B_RINT], 0.0))


@njit(cache=True)
def _draw(power_w: float, dt_s: float, pb: F64, st: F64, table: F64) -> None:
    # Terminal voltage and current solve V = OCV - I R, I = P / V (+ base load); one
    # fixed-point pass from the previous voltage is exact enough at 250 Hz.
    v = max(st[_S_V], 1.0)
    current = power_w / v + pb[_B_BASE]
    st[_S_V] = _terminal_voltage(st[_S_MAH], current, pb, table)
    st[_S_I] = current
    st[_S_P] = power_w
    st[_S_MAH] += current * dt_s / 3.6


@njit(cache=True)
def _step_rotors(omega_rad_s: F64, c_m: F64, dt_s: float, pb: F64, st: F64,
                 table: F64) -> None:
    power = motors_power_w(omega_rad_s, c_m, pb[_B_KV], pb[_B_R], pb[_B_I0])
    _draw(power / pb[_B_EFF], dt_s, pb, st, table)


#: for a caller that fuses the pack into its own compiled step (the plant's):
#: ``step_rotors_kernel(omega, c_m, dt_s, pb, st, LIPO_OCV_V)`` on :meth:`Battery.arrays`,
#: the terminal voltage at ``st[S_VOLTAGE]``
step_rotors_kernel = _step_rotors
S_VOLTAGE = _S_V
LIPO_OCV_V = _LIPO_OCV_V


class Battery:
    """Stateful pack. ``step`` once per physics tick with the rotor speeds and torques.
    ``voltage_v`` (terminal), ``current_a``, ``power_w`` (drawn from the pack) and
    ``consumed_mah`` are the state after the last step."""

    def __init__(self, params: BatteryParams, powertrain: Powertrain):
        self.p = params
        self.pt = powertrain
        self._kv = powertrain.motor_kv_rpm_per_v * 2.0 * math.pi / 60.0  # rad/s per V
        pb = np.empty(_B_N)
        pb[_B_KV] = self._kv
        pb[_B_R] = powertrain.motor_resistance_ohm
        pb[_B_I0] = powertrain.motor_no_load_current_a
        pb[_B_EFF] = powertrain.esc_efficiency
        pb[_B_BASE] = params.base_load_a
        pb[_B_CELLS] = params.cells
        pb[_B_CAPACITY] = params.capacity_mah
        pb[_B_RINT] = params.internal_resistance_ohm
        self._pb = pb
        self._st = np.zeros(_S_N)
        self.cells_lost = 0
        self.reset()

    def set_cells_lost(self, n: int) -> None:
        """``n`` of the series cells failed shorted (0: none): the pack's open-circuit voltage
        and internal resistance become those of the remaining cells; the terminal voltage is
        re-evaluated at the present current (a fault of :mod:`hitl_bridge.sim.faults`)."""
        cells = self.p.cells
        if not 0 <= n < cells:
            raise ValueError(f"cells lost must be 0..{cells - 1}, got {n}")
        self.cells_lost = n
        pb = self._pb
        pb[_B_CELLS] = cells - n
        # n = 0 restores the configured values themselves (bit for bit)
        r = self.p.internal_resistance_ohm
        pb[_B_RINT] = r if n == 0 else r * (cells - n) / cells
        st = self._st
        st[_S_V] = _terminal_voltage(st[_S_MAH], st[_S_I], pb, _LIPO_OCV_V)

    def reset(self) -> None:
        st = self._st
        st[_S_MAH] = (1.0 - self.p.initial_state_of_charge) * self.p.capacity_mah
        st[_S_I] = self.p.base_load_a
        st[_S_P] = 0.0
        st[_S_V] = _terminal_voltage(st[_S_MAH], st[_S_I], self._pb, _LIPO_OCV_V)

    def arrays(self) -> tuple[F64, F64]:
        """The packed parameters and state (updated in place, never replaced) for
        :data:`step_rotors_kernel`."""
        return self._pb, self._st

    @property
    def voltage_v(self) -> float:
        return float(self._st[_S_V])

    @property
    def current_a(self) -> float:
        return float(self._st[_S_I])

    @property
    def power_w(self) -> float:
        return float(self._st[_S_P])

    @property
    def consumed_mah(self) -> float:
        return float(self._st[_S_MAH])

    @property
    def state_of_charge(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.p.capacity_mah)

    @property
    def remaining(self) -> float:
        """Fraction of the capacity left, 0..1 (BATTERY_STATUS.battery_remaining / 100)."""
        return self.state_of_charge

    @property
    def cell_voltage_v(self) -> float:
        return self.voltage_v / self.p.cells

    def step(self, omega_rad_s: F64, torque_n_m: F64, dt_s: float) -> None:
        """Draw the power of the motors (shape (n,) speeds rad/s and shaft torques N m)."""
        pt = self.pt
        power = 0.0
        for i in range(omega_rad_s.shape[0]):
            power += motor_electrical_power_w(float(omega_rad_s[i]), float(torque_n_m[i]),
                                              self._kv, pt.motor_resistance_ohm,
                                              pt.motor_no_load_current_a)
        _draw(power / pt.esc_efficiency, dt_s, self._pb, self._st, _LIPO_OCV_V)

    def step_rotors(self, omega_rad_s: F64, c_m: F64, dt_s: float) -> None:
        """:meth:`step` for rotors whose torque is c_M w^2 (one compiled call; the plant's)."""
        _step_rotors(omega_rad_s, c_m, dt_s, self._pb, self._st, _LIPO_OCV_V)
