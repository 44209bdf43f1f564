"""The plant's battery on the simulator link: BATTERY_STATUS from the simulator side.

The stand-in autopilot only knows what comes over the wire, so the simulator side
(:class:`~hitl_bridge.bridge.lockstep.SimBridge`, and with it the in-process loopback) sends the
plant's pack as BATTERY_STATUS (id 0) every :data:`BATTERY_INTERVAL_US` of sim time, stamped on
the tick grid (deterministic: the same bytes in the loopback as over TCP). The
:class:`~hitl_bridge.standin.autopilot_peer.AutopilotPeer` decodes it into a
:class:`BatteryReading`, which the ground-station side shows.

PX4 SITL ignores this message on the simulator link (simulator_mavlink handles only HIL and a
few other ids) and simulates its own battery (SIM_BAT_* parameters); only the stand-in uses it.

Two implementations, as each HIL message (:mod:`.hil`): the reference
:func:`encode_battery_status` / :func:`decode_battery_status` (pymavlink), and the compiled fast
path :func:`battery_status_frame` / :func:`parse_battery_status`, byte and bit identical.

Wire units: cell voltages mV (a 12S pack is split into ``voltages[0..9]`` and
``voltages_ext[0..3]``, 0xFFFF/0 = absent), current cA, consumed mAh, remaining %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.mavlink.hil import STRUCT_REFUSED
from hitl_bridge.mavlink.mav import MAVLinkMessage, RawFrame
from hitl_bridge.mavlink.wire import (
    HEADER_LEN_V2,
    U8,
    RBuf,
    finish_frame,
    get_int,
    get_uint,
    put_int,
)

#: 5 Hz on the sim clock (a multiple of every physics step the configs use)
BATTERY_INTERVAL_US = 200_000
BATTERY_STATUS = mavlink2.MAVLink_battery_status_message
ID_BATTERY_STATUS = mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS
_UNPACK = BATTERY_STATUS.unpacker.unpack
_CELL_ABSENT = 0xFFFF
_LEN = int(BATTERY_STATUS.unpacker.size)
_EXTRA = int(BATTERY_STATUS.crc_extra)
_FUNCTION_ALL = mavlink2.MAV_BATTERY_FUNCTION_ALL
_TYPE_LIPO = mavlink2.MAV_BATTERY_TYPE_LIPO


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """What BATTERY_STATUS said: pack voltage V (sum of the cells), current A (NaN unknown),
    consumed mAh (NaN unknown), remaining fraction 0..1 (NaN unknown), number of cells."""

    voltage_v: float
    current_a: float
    consumed_mah: float
    remaining: float
    cells: int


def _battery_fields(voltage_v: float, current_a: float, consumed_mah: float, remaining: float,
                    cells: int) -> tuple[list[int], list[int], int, int, int]:
    """(voltages[10], voltages_ext[4], current cA, consumed mAh, remaining %) on the wire."""
    n = max(1, min(int(cells), 14))
    cell_mv = min(int(round(voltage_v / n * 1000.0)), 0xFFFE) if math.isfinite(voltage_v) \
        else _CELL_ABSENT
    volts = [cell_mv if i < n else _CELL_ABSENT for i in range(10)]
    ext = [cell_mv if i + 10 < n else 0 for i in range(4)]  # 0 = absent in voltages_ext
    ca = max(min(round(current_a * 100.0), 32767), -1) if math.isfinite(current_a) else -1
    mah = round(consumed_mah) if math.isfinite(consumed_mah) else -1
    pct = max(min(round(remaining * 100.0), 100), 0) if math.isfinite(remaining) else -1
    return volts, ext, ca, mah, pct


def encode_battery_status(voltage_v: float, current_a: float, consumed_mah: float,
                          remaining: float, cells: int) -> MAVLinkMessage:
    """The reference: BATTERY_STATUS (id 0, all functions, LiPo) of a pack of ``cells`` equal
    cells at ``voltage_v`` V (NaN: cells absent), ``current_a`` A, ``consumed_mah`` mAh and
    ``remaining`` 0..1 (NaN: unknown, sent as -1)."""
    volts, ext, ca, mah, pct = _battery_fields(voltage_v, current_a, consumed_mah, remaining,
                                               cells)
    return BATTERY_STATUS(0, mavlink2.MAV_BATTERY_FUNCTION_ALL, mavlink2.MAV_BATTERY_TYPE_LIPO,
                          32767, volts, ca, mah, -1, pct, 0, 0, ext, 0, 0)


@njit(cache=True)
def _battery_kernel(buf: U8, off: int, seq: int, sysid: int, compid: int, voltage_v: float,
                    current_a: float, consumed_mah: float, remaining: float, cells: int) -> int:
    """BATTERY_STATUS framed at ``buf[off]`` with :func:`_battery_fields`' arithmetic; the
    offset past the frame, or :data:`~hitl_bridge.mavlink.hil.STRUCT_REFUSED` for a value
    outside its wire field (the reference's struct refuses it)."""
    n = max(1, min(cells, 14))
    if math.isfinite(voltage_v):
        mv = np.rint(voltage_v / n * 1000.0)
        if mv < 0:
            return STRUCT_REFUSED
        cell_mv = int(min(mv, 65534.0))
    else:
        cell_mv = _CELL_ABSENT
    ca = int(max(min(np.rint(current_a * 100.0), 32767.0), -1.0)) if math.isfinite(current_a) \
        else -1
    if math.isfinite(consumed_mah):
        mah_f = np.rint(consumed_mah)
        if not -2147483648.0 <= mah_f <= 2147483647.0:
            return STRUCT_REFUSED
        mah = int(mah_f)
    else:
        mah = -1
    pct = int(max(min(np.rint(remaining * 100.0), 100.0), 0.0)) if math.isfinite(remaining) \
        else -1
    p = off + HEADER_LEN_V2
    put_int(buf, p, mah, 4)
    put_int(buf, p + 4, -1, 4)  # energy_consumed: unknown
    put_int(buf, p + 8, 32767, 2)  # temperature: unknown
    for i in range(10):
        put_int(buf, p + 10 + 2 * i, cell_mv if i < n else _CELL_ABSENT, 2)
    put_int(buf, p + 30, ca, 2)
    buf[p + 32] = 0  # id
    buf[p + 33] = _FUNCTION_ALL
    buf[p + 34] = _TYPE_LIPO
    put_int(buf, p + 35, pct, 1)
    put_int(buf, p + 36, 0, 4)  # time_remaining
    buf[p + 40] = 0  # charge_state
    for i in range(4):
        put_int(buf, p + 41 + 2 * i, cell_mv if i + 10 < n else 0, 2)
    buf[p + 49] = 0  # mode
    put_int(buf, p + 50, 0, 4)  # fault_bitmask
    return finish_frame(buf, off, _LEN, ID_BATTERY_STATUS, _EXTRA, seq, sysid, compid)


def battery_status_frame(voltage_v: float, current_a: float, consumed_mah: float,
                         remaining: float, cells: int, buf: U8, off: int, seq: int, sysid: int,
                         compid: int) -> int:
    """The fast path of :func:`encode_battery_status`: an unsigned MAVLink 2 frame at
    ``buf[off]`` (66 bytes room), the bytes of the reference's ``msg.pack(mav)``. Returns the
    offset past the frame; raises as the reference."""
    end: int = _battery_kernel(buf, off, seq, sysid, compid, float(voltage_v), float(current_a),
                               float(consumed_mah), float(remaining), int(cells))
    if end < 0:
        encode_battery_status(voltage_v, current_a, consumed_mah, remaining,
                              cells).pack(mavlink2.MAVLink(None, sysid, compid))  # raises
        raise ValueError("BATTERY_STATUS: a value cannot be sent")  # pragma: no cover
    return end


def plant_battery_frame(plant: Any, buf: U8, off: int, seq: int, sysid: int,
                        compid: int) -> int:
    """:func:`battery_status_frame` of ``plant.battery`` (a
    :class:`hitl_bridge.sim.battery.Battery`)."""
    b = plant.battery
    return battery_status_frame(b.voltage_v, b.current_a, b.consumed_mah, b.remaining,
                                b.p.cells, buf, off, seq, sysid, compid)


@njit(cache=True)
def _battery_parse(p: RBuf) -> tuple[float, float, float, float, int, int]:
    """:func:`decode_battery_status`'s arithmetic on a full-length payload: (voltage V,
    current A, consumed mAh, remaining 0..1, cells, battery_remaining as sent)."""
    total = 0
    cells = 0
    for i in range(10):
        v = get_uint(p, 10 + 2 * i, 2)
        if v != _CELL_ABSENT:
            total += v
            cells += 1
    for i in range(4):
        v = get_uint(p, 41 + 2 * i, 2)
        if v != 0 and v != _CELL_ABSENT:
            total += v
            cells += 1
    consumed = get_int(p, 0, 4)
    current = get_int(p, 30, 2)
    remaining = get_int(p, 35, 1)
    return (total * 1e-3 if cells else math.nan, current * 0.01 if current >= 0 else math.nan,
            float(consumed) if consumed >= 0 else math.nan,
            remaining * 0.01 if remaining >= 0 else math.nan, cells, remaining)


def parse_battery_status(frame: RawFrame) -> tuple[BatteryReading, int]:
    """The fast path of :func:`decode_battery_status`: the reading, and ``battery_remaining``
    as sent (-1..100 is valid)."""
    v, a, mah, rem, cells, raw = _battery_parse(frame.payload)
    return BatteryReading(voltage_v=v, current_a=a, consumed_mah=mah, remaining=rem,
                          cells=int(cells)), int(raw)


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
