"""CRC-valid MAVLink frames with extreme field values, for the fuzz test
(tests/standin/test_fuzz_frames.py) and scripts/fuzz_links.py.

For a message class and a valid baseline (the values a handler would act on), :func:`cases`
yields each field in turn set to each extreme of its wire type (floats: NaN, +inf, -inf, 0,
the largest and the most negative finite value; integers: 0, the type's min and max; strings:
empty and 0xFF bytes; arrays: the whole array and its first element), then every field at once
at the k-th extreme of its type. :func:`garbage` makes the non-CRC-valid kinds (random bytes,
mutated and truncated frames, huge length fields). Everything is packed by pymavlink.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_FLOATS = (math.nan, math.inf, -math.inf, 0.0, FLT_MAX, -FLT_MAX)
_DOUBLES = (math.nan, math.inf, -math.inf, 0.0, 1.7976931348623157e308, -1.7976931348623157e308)


def extremes(ftype: str, length: int = 0) -> tuple[Any, ...]:
    """The extreme values of a pymavlink field type (``float``, ``uint16_t``, ``char`` ...);
    ``length``: a char field's size."""
    if ftype == "float":
        return _FLOATS
    if ftype == "double":
        return _DOUBLES
    if ftype == "char":
        return (b"", b"\xff" * max(length, 1))
    bits = int("".join(ch for ch in ftype if ch.isdigit()))
    if ftype.startswith("u"):
        return (0, 2**bits - 1)
    return (0, -(2 ** (bits - 1)), 2 ** (bits - 1) - 1)


def _zero(ftype: str) -> Any:
    return b"" if ftype == "char" else 0.0 if ftype in ("float", "double") else 0


@dataclass(frozen=True, slots=True)
class Case:
    """One fuzzed message: ``label`` says which field(s) got which value; ``values`` are all
    the message's fields (arrays as lists)."""

    label: str
    values: dict[str, Any]
    cls: type[Any]

    def message(self) -> Any:
        return self.cls(**self.values)


def fields(cls: type[Any]) -> list[tuple[str, str, int]]:
    """(name, type, array length or 0) of each field of a message class, in its declared
    order."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return [(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]


def baseline(cls: type[Any], **given: Any) -> dict[str, Any]:
    """Every field of ``cls`` zero (arrays of zeros, empty strings), then ``given``."""
    out: dict[str, Any] = {}
    for name, ftype, n in fields(cls):
        out[name] = [_zero(ftype)] * n if n and ftype != "char" else _zero(ftype)
    unknown = set(given) - set(out)
    if unknown:
        raise ValueError(f"{cls.msgname}: no fields {sorted(unknown)}")
    out.update(given)
    return out


def cases(cls: type[Any], base: dict[str, Any]) -> Iterator[Case]:
    """The fuzz cases of the module doc, from the valid ``base`` (see :func:`baseline`)."""
    specs = fields(cls)
    for name, ftype, n in specs:
        is_array = bool(n) and ftype != "char"
        for v in extremes(ftype, n):
            vals = dict(base)
            if is_array:
                vals[name] = [v] * n
                yield Case(f"{cls.msgname}.{name}[:]={v!r}", vals, cls)
                vals = dict(base)
                vals[name] = [v] + list(base[name][1:])
                yield Case(f"{cls.msgname}.{name}[0]={v!r}", vals, cls)
            else:
                vals[name] = v
                yield Case(f"{cls.msgname}.{name}={v!r}", vals, cls)
    depth = max(len(extremes(t, n)) for _, t, n in specs)
    for k in range(depth):
        vals = {}
        for name, ftype, n in specs:
            ext = extremes(ftype, n)
            v = ext[k % len(ext)]
            vals[name] = [v] * n if n and ftype != "char" else v
        yield Case(f"{cls.msgname}.*=extreme[{k}]", vals, cls)


def garbage(rng: random.Random, valid: bytes) -> bytes:
    """One chunk that is not a valid frame: random bytes, ``valid`` with a byte flipped, cut
    short, or with a huge length field (the CRC then fails)."""
    kind = rng.randrange(4)
    if kind == 0:
        return rng.randbytes(rng.randrange(1, 300))
    if kind == 1:
        b = bytearray(valid)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        return bytes(b)
    if kind == 2:
        return valid[:rng.randrange(1, len(valid))]
    b = bytearray(valid)
    b[1] = 255  # payload length field at its largest: the frame "continues" into what follows
    return bytes(b)


def pack(mav: mavlink2.MAVLink, msg: Any) -> bytes:
    """``msg`` packed by pymavlink with ``mav``'s ids and sequence (advanced)."""
    frame: bytes = msg.pack(mav, force_mavlink1=False)
    mav.seq = (mav.seq + 1) & 0xFF
    return frame


# --------------------------------------------------------------------------- the handled ids
# Valid baselines of what each link's handlers act on (their dispatch tables: SimBridge and
# RealtimeBridge.handlers, AutopilotPeer.handlers, GcsServer.handlers and COMMAND_RULES).
# The tests check that these cover the tables, so a new handler needs a baseline here.
_M = mavlink2
LAT_E7, LON_E7 = 473977420, 85455940  #: near the configs' home (Zurich)
SIM_SET_INTERVAL = dict(command=_M.MAV_CMD_SET_MESSAGE_INTERVAL, param1=115.0, param2=5000.0)


def sim_bases() -> dict[int, dict[str, Any]]:
    """What the simulator bridges act on (from the autopilot)."""
    return {
        _M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS: dict(controls=[0.5] * 8 + [0.0] * 8,
                                                      mode=128, flags=1),
        _M.MAVLINK_MSG_ID_HEARTBEAT: dict(type=22, autopilot=12, system_status=3,
                                          mavlink_version=3),
        _M.MAVLINK_MSG_ID_COMMAND_LONG: SIM_SET_INTERVAL,
    }


def sensor_base(t_us: int) -> dict[str, Any]:
    """A plausible HIL_SENSOR at rest (all fields)."""
    return baseline(_M.MAVLink_hil_sensor_message, time_usec=t_us, zacc=-9.81, xmag=0.2,
                    zmag=0.4, abs_pressure=1013.0, temperature=15.0, fields_updated=0x1FFF)


def peer_bases(t_us: int) -> dict[int, dict[str, Any]]:
    """What the stand-in acts on (from the simulator), at sim time ``t_us``."""
    return {
        _M.MAVLINK_MSG_ID_HIL_SENSOR: sensor_base(t_us),
        _M.MAVLINK_MSG_ID_HIL_GPS: dict(time_usec=t_us, fix_type=3, lat=LAT_E7, lon=LON_E7,
                                        alt=488000, eph=80, epv=120, satellites_visible=12),
        _M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: dict(
            time_usec=t_us, attitude_quaternion=[1.0, 0.0, 0.0, 0.0], lat=LAT_E7, lon=LON_E7,
            alt=488000),
        _M.MAVLINK_MSG_ID_BATTERY_STATUS: dict(voltages=[4000] * 6 + [65535] * 4,
                                               current_battery=1000, battery_remaining=90),
    }


def gcs_bases() -> list[tuple[int, dict[str, Any]]]:
    """What the ground-station server acts on, COMMAND_LONG and COMMAND_INT once per command
    it runs (sent to sysid 1, compid 1)."""
    from hitl_bridge.standin.gcs import COMMAND_RULES

    target = dict(target_system=1, target_component=1)
    out: list[tuple[int, dict[str, Any]]] = []
    for mid in (_M.MAVLINK_MSG_ID_COMMAND_LONG, _M.MAVLINK_MSG_ID_COMMAND_INT):
        for cmd in COMMAND_RULES:
            base: dict[str, Any] = dict(command=cmd, **target)
            if cmd in (_M.MAV_CMD_SET_MESSAGE_INTERVAL, _M.MAV_CMD_REQUEST_MESSAGE,
                       _M.MAV_CMD_GET_MESSAGE_INTERVAL):
                base.update(param1=30.0, param2=100000.0)  # ATTITUDE at 10 Hz
            out.append((mid, base))
    out += [
        (_M.MAVLINK_MSG_ID_SET_MODE, dict(target_system=1, base_mode=1,
                                          custom_mode=(4 << 16) | (3 << 24))),
        (_M.MAVLINK_MSG_ID_MANUAL_CONTROL, dict(target=1, z=500)),
        (_M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, target),
        (_M.MAVLINK_MSG_ID_PARAM_REQUEST_READ, dict(param_id=b"MPC_XY_VEL_MAX",
                                                    param_index=-1, **target)),
        (_M.MAVLINK_MSG_ID_PARAM_SET, dict(param_id=b"MPC_XY_VEL_MAX", param_value=5.0,
                                           param_type=9, **target)),
        (_M.MAVLINK_MSG_ID_MISSION_COUNT, target),
        (_M.MAVLINK_MSG_ID_MISSION_ITEM_INT, dict(frame=6, command=16, x=LAT_E7, y=LON_E7,
                                                  z=10.0, autocontinue=1, **target)),
        (_M.MAVLINK_MSG_ID_MISSION_ITEM, dict(frame=3, command=16, x=LAT_E7 * 1e-7,
                                              y=LON_E7 * 1e-7, z=10.0, autocontinue=1,
                                              **target)),
        # a geofence circle and a rally point (their uploads: mission_type 1 and 2)
        (_M.MAVLINK_MSG_ID_MISSION_ITEM_INT, dict(frame=5, command=5003, param1=500.0,
                                                  x=LAT_E7, y=LON_E7, mission_type=1, **target)),
        (_M.MAVLINK_MSG_ID_MISSION_ITEM_INT, dict(frame=6, command=5100, x=LAT_E7, y=LON_E7,
                                                  z=30.0, mission_type=2, **target)),
        (_M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, target),
        (_M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, target),
        (_M.MAVLINK_MSG_ID_MISSION_REQUEST, target),
        (_M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL, target),
        (_M.MAVLINK_MSG_ID_MISSION_SET_CURRENT, target),
        (_M.MAVLINK_MSG_ID_MISSION_ACK, target),
    ]
    return out


def all_cases(bases: list[tuple[int, dict[str, Any]]]) -> list[tuple[int, Case]]:
    """Every :func:`cases` of every (message id, baseline)."""
    out: list[tuple[int, Case]] = []
    for mid, base in bases:
        cls = _M.mavlink_map[mid]
        out += [(mid, c) for c in cases(cls, baseline(cls, **base))]
    return out
