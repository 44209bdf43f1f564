"""The plant's battery on the simulator link: BATTERY_STATUS from the simulator side.

The stand-in autopilot only knows what comes over the wire, so the simulator side
(:class:`~hitl_bridge.bridge.lockstep.SimBridge`, and with it the in-process loopback) sends the
plant's pack as BATTERY_STATUS (id 0) every :data:`BATTERY_INTERVAL_US` of sim time, stamped on
the tick grid (deterministic: the same bytes in the loopback as over TCP). The
:class:`~hitl_bridge.standin.autopilot_peer.AutopilotPeer` decodes it into a
:class:`BatteryReading`, which the ground-station side shows.

PX4 SITL ignores this message on the simulator link (simulator_mavlink handles only HIL and a
few other ids) and simulates its own battery (SIM_BAT_* parameters); only the stand-in uses it.

Wire units: cell voltages mV (a 12S pack is split into ``voltages[0..9]`` and
``voltages_ext[0..3]``, 0xFFFF/0 = absent), current cA, consumed mAh, remaining %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.mav import RawFrame

#: 5 Hz on the sim clock (a multiple of every physics step the configs use)
BATTERY_INTERVAL_US = 200_000
BATTERY_STATUS = mavlink2.MAVLink_battery_status_message
ID_BATTERY_STATUS = mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS
_UNPACK = BATTERY_STATUS.unpacker.unpack
_CELL_ABSENT = 0xFFFF


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """What BATTERY_STATUS said: pack voltage V (sum of the cells), current A (NaN unknown),
    consumed mAh (NaN unknown), remaining fraction 0..1 (NaN unknown), number of cells."""

    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining: float
    cells: int


def battery_status_payload(voltage_v: float, current_a: float, consumed_mah: float,
                           remaining: float, cells: int) -> bytes:
    """Full-length BATTERY_STATUS payload (for ``MavEndpoint.frame_payload``) of a pack of
    ``cells`` equal cells at ``voltage_v`` V. ``remaining`` is 0..1."""
    n = max(1, min(int(cells), 14))
    cell_mv = min(int(round(voltage_v / n * 1000.0)), 0xFFFE) if math.isfinite(voltage_v) \
        else _CELL_ABSENT
    volts = [cell_mv if i < n else _CELL_ABSENT for i in range(10)]
    ext = [cell_mv if i + 10 < n else 0 for i in range(4)]  # 0 = absent in voltages_ext
    ca = max(min(round(current_a * 100.0), 32767), -1) if math.isfinite(current_a) else -1
    mah = round(consumed_mah) if math.isfinite(consumed_mah) else -1
    pct = max(min(round(remaining * 100.0), 100), 0) if math.isfinite(remaining) else -1
    msg = BATTERY_STATUS(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO,
                         32767, volts, ca, mah, -1, pct, 0, 0, ext, 0, 0)
    payload: bytes = msg.pack(mavlink2.MAVLink(None, 1, 1))[10:-2]
    size = BATTERY_STATUS.unpacker.size
    return payload + bytes(size - len(payload))


def plant_battery_payload(plant: Any) -> bytes:
    """:func:`battery_status_payload` of ``plant.battery`` (a
    :class:`hitl_bridge.sim.battery.Battery`)."""
    b = plant.battery
    return battery_status_payload(b.voltage_v, b.current_a, b.consumed_mah, b.remaining,
                                  b.p.cells)


def decode_battery_status(frame: RawFrame) -> BatteryReading:
    """The reading of a BATTERY_STATUS frame (absent cells skipped)."""
    f = _UNPACK(frame.payload)
    # field order of the wire (pymavlink's ordered_fields): current_consumed, energy_consumed,
    # temperature, voltages[10], current_battery, id, battery_function, type,
    # battery_remaining, time_remaining, charge_state, voltages_ext[4], mode, fault_bitmask
    consumed, _energy, _temp = f[0], f[1], f[2]
    volts = f[3:13]
    current = f[13]
    remaining = f[17]
    ext = f[20:24]
    cells = [v for v in volts if v != _CELL_ABSENT] + [v for v in ext if v not in (0,
                                                                                  _CELL_ABSENT)]
    return BatteryReading(
        voltage_v=sum(cells) * 1e-3 if cells else math.nan,
        current_a=current * 0.01 if current >= 0 else math.nan,
        consumed_mah=float(consumed) if consumed >= 0 else math.nan,
        remaining=remaining * 0.01 if remaining >= 0 else math.nan,
        cells=len(cells))
