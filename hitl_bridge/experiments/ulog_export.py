"""A run directory as a ULog with PX4's topic names (``hitl-bridge export-ulog RUN_DIR``), so
that Flight Review, PlotJuggler and pyulog show a stand-in run as they show a PX4 log.

Topics (PX4's uORB names and field names; one sample per log row, at the control rate, except
where a divisor is given), from the run log's columns:

=========================  ==================================================================
``vehicle_attitude``        ``q[4]`` (w, x, y, z; FRD -> NED) of the estimate
``vehicle_attitude_setpoint``  ``q_d[4]`` of the attitude reference
``vehicle_angular_velocity``   ``xyz[3]`` body rates, rad/s
``vehicle_local_position``  ``x, y, z`` (NED from home, m), ``vx, vy, vz`` (m/s), ``ref_lat,
                            ref_lon, ref_alt`` (the home)
``vehicle_global_position`` ``lat, lon`` (deg), ``alt`` (m), every 25th row (10 Hz)
``actuator_outputs``        ``noutputs = 8``, ``output[16]``: rotors 1-4 and the pusher 0..1,
                            aileron and ruddervators -1..1 of their maximum deflection
``airspeed_validated``      ``true_airspeed_m_s``, 10 Hz
``battery_status``          ``voltage_v, current_a, remaining`` (0..1), 10 Hz
``vehicle_status``          ``arming_state`` (1 standby, 2 armed), ``nav_state`` (3 mission),
                            ``vehicle_type`` (1 rotary wing, 2 fixed wing), ``is_vtol``,
                            ``in_transition_mode``, 10 Hz
=========================  ==================================================================

The true state goes where PX4 logs its estimate's (position, velocity, rates), as in
summary.json's metrics; ``vehicle_attitude`` is the stand-in's estimate (the ideal estimator's
is the truth). Timestamps are the sim time in µs (PX4's time since boot).

Written by hand, following the ULog specification
(https://docs.px4.io/main/en/dev_log/ulog_file_format.html, file version 1): pyulog (1.3)
has ``ULog.write_ulog``, but only to write back a ULog it has parsed: it has no public way to
define a topic or add samples (its ``MessageFormat`` and ``Data`` objects are built from the
bytes of a file), and it packs every field of every sample with ``struct.pack``. Here each
topic is one numpy structured array (the wire layout: message header, msg_id, then the fields,
packed) and the records of all topics are merged by timestamp in one vectorized copy. pyulog
reads the result (tests/experiments/test_ulog_export.py).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge import __version__

F64 = NDArray[np.float64]
Columns = dict[str, F64]

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
MSG_FLAG_BITS, MSG_FORMAT, MSG_INFO, MSG_ADD_LOGGED, MSG_DATA = b"B", b"F", b"I", b"A", b"D"
#: ULog type name -> numpy type (little endian)
_TYPES = {"uint64_t": "<u8", "float": "<f4", "double": "<f8", "uint8_t": "u1", "bool": "u1",
          "uint32_t": "<u4", "int32_t": "<i4"}
#: rows between two samples of the slow topics (10 Hz at the 250 Hz control rate)
SLOW = 25


class UlogExportError(ValueError):
    """The run directory cannot be exported (no log, no configuration)."""


@dataclass(frozen=True)
class Field:
    type: str  #: ULog base type (uint64_t, float, ...)
    name: str
    count: int = 0  #: array length; 0 for a scalar


@dataclass(frozen=True)
class Topic:
    name: str
    fields: tuple[Field, ...]  #: after ``uint64_t timestamp``
    #: values of each field, (n,) or (n, count), from the log columns and the run's context
    values: Callable[[Columns, dict[str, Any]], dict[str, Any]]
    every: int = 1  #: one sample every ``every`` rows

    def format_text(self) -> str:
        parts = ["uint64_t timestamp"]
        parts += [f"{f.type}[{f.count}] {f.name}" if f.count else f"{f.type} {f.name}"
                  for f in self.fields]
        return f"{self.name}:" + "".join(p + ";" for p in parts)

    def dtype(self) -> np.dtype[Any]:
        """A data message's wire layout: header (size, 'D'), msg_id, timestamp, fields."""
        fields: list[tuple[str, str] | tuple[str, str, tuple[int]]] = [
            ("_size", "<u2"), ("_type", "u1"), ("_msg_id", "<u2"), ("timestamp", "<u8")]
        for f in self.fields:
            fields.append((f.name, _TYPES[f.type], (f.count,)) if f.count
                          else (f.name, _TYPES[f.type]))
        return np.dtype(fields)  # packed: no alignment, as ULog's wire format


def _quat(roll_deg: F64, pitch_deg: F64, yaw_deg: F64) -> F64:
    """(n, 4) q_wxyz of ZYX Euler angles in degrees (vectorized core.rotations.euler_to_quat)."""
    r, p, y = (np.radians(a) * 0.5 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)


def _outputs(d: Columns, ctx: dict[str, Any]) -> dict[str, Any]:
    n = d["t_s"].size
    out = np.zeros((n, 16))
    for i, name in enumerate(("throttle_1", "throttle_2", "throttle_3", "throttle_4",
                              "throttle_pusher")):
        out[:, i] = d[name]
    for i, name in enumerate(("aileron", "ruddervator_right", "ruddervator_left"), start=5):
        out[:, i] = d[f"{name}_deg"] / ctx["max_deflection_deg"][name]
    return {"noutputs": np.full(n, 8), "output": out}


def _global(d: Columns, ctx: dict[str, Any]) -> dict[str, Any]:
    import pymap3d

    lat0, lon0, alt0 = ctx["home"]
    lat, lon, alt = pymap3d.ned2geodetic(d["north_m"], d["east_m"], d["down_m"],
                                         lat0, lon0, alt0)
    return {"lat": lat, "lon": lon, "alt": alt}


def _status(d: Columns, ctx: dict[str, Any]) -> dict[str, Any]:
    vtol = np.nan_to_num(d["vtol_state"], nan=3.0)  # MAV_VTOL_STATE: 1, 2 transitions, 4 FW
    return {"arming_state": np.where(d["armed"] > 0.5, 2, 1),
            "nav_state": np.full(vtol.size, 3 if ctx["mission"] else 4),
            "vehicle_type": np.where(vtol == 4, 2, 1), "is_vtol": np.ones(vtol.size),
            "in_transition_mode": (vtol == 1) | (vtol == 2)}


TOPICS: tuple[Topic, ...] = (
    Topic("vehicle_attitude", (Field("float", "q", 4),),
          lambda d, c: {"q": _quat(d["roll_est_deg"], d["pitch_est_deg"], d["yaw_est_deg"])}),
    Topic("vehicle_attitude_setpoint", (Field("float", "q_d", 4),),
          lambda d, c: {"q_d": _quat(d["roll_ref_deg"], d["pitch_ref_deg"],
                                     d["yaw_ref_deg"])}),
    Topic("vehicle_angular_velocity", (Field("float", "xyz", 3),),
          lambda d, c: {"xyz": np.radians(np.stack([d["p_deg_s"], d["q_deg_s"],
                                                    d["r_deg_s"]], axis=1))}),
    Topic("vehicle_local_position",
          tuple(Field("float", k) for k in ("x", "y", "z", "vx", "vy", "vz"))
          + (Field("double", "ref_lat"), Field("double", "ref_lon"), Field("float", "ref_alt")),
          lambda d, c: {"x": d["north_m"], "y": d["east_m"], "z": d["down_m"],
                        "vx": d["vn_m_s"], "vy": d["ve_m_s"], "vz": d["vd_m_s"],
                        "ref_lat": c["home"][0], "ref_lon": c["home"][1],
                        "ref_alt": c["home"][2]}),
    Topic("vehicle_global_position", (Field("double", "lat"), Field("double", "lon"),
                                      Field("float", "alt")), _global, SLOW),
    Topic("actuator_outputs", (Field("uint32_t", "noutputs"), Field("float", "output", 16)),
          _outputs),
    Topic("airspeed_validated", (Field("float", "true_airspeed_m_s"),),
          lambda d, c: {"true_airspeed_m_s": d["airspeed_m_s"]}, SLOW),
    Topic("battery_status", (Field("float", "voltage_v"), Field("float", "current_a"),
                             Field("float", "remaining")),
          lambda d, c: {"voltage_v": d["battery_v"], "current_a": d["battery_a"],
                        "remaining": d["battery_remaining"]}, SLOW),
    Topic("vehicle_status", (Field("uint8_t", "arming_state"), Field("uint8_t", "nav_state"),
                             Field("uint8_t", "vehicle_type"), Field("bool", "is_vtol"),
                             Field("bool", "in_transition_mode")), _status, SLOW),
)


def _message(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<H", len(body)) + kind + body


def _info(key: str, value: str) -> bytes:
    data = value.encode()
    k = f"char[{len(data)}] {key}".encode()
    return _message(MSG_INFO, bytes([len(k)]) + k + data)


def _context(run_dir: Path) -> dict[str, Any]:
    import yaml

    cfg = run_dir / "config"
    try:
        sim = yaml.safe_load((cfg / "sim.yaml").read_text())
        vehicle = yaml.safe_load((cfg / "vehicle.yaml").read_text())
        scenario = json.loads((cfg / "scenario.json").read_text())
        home = sim["home"]
        surfaces = vehicle["surfaces"]
        return {"home": (float(home["lat_deg"]), float(home["lon_deg"]),
                         float(home["alt_msl_m"])),
                "max_deflection_deg": {k: float(surfaces[k]["max_deflection_deg"])
                                       for k in ("aileron", "ruddervator_right",
                                                 "ruddervator_left")},
                "mission": "mission" in str(scenario.get("reference", {}).get("type")),
                "scenario": str(scenario.get("name", run_dir.name)),
                "controller": str(scenario.get("controller", ""))}
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise UlogExportError(f"{run_dir}: expected a run directory with config/sim.yaml, "
                              f"vehicle.yaml and scenario.json ({type(exc).__name__}: "
                              f"{exc})") from None


def export_ulog(run_dir: str | Path, out: str | Path | None = None) -> Path:
    """Write ``out`` (default ``RUN_DIR/log.ulg``) from a run directory (module doc); returns
    its path. Raises :class:`UlogExportError` if the directory has no log or no config."""
    from hitl_bridge.experiments.runlog_io import read_log

    run_dir = Path(run_dir)
    if not any((run_dir / n).exists() for n in ("log.parquet", "log.csv")):
        raise UlogExportError(f"{run_dir}: no log.parquet or log.csv (fly it with a log)")
    ctx = _context(run_dir)
    d = read_log(run_dir)
    t_us = np.round(d["t_s"] * 1e6).astype(np.uint64)
    n = t_us.size
    if n == 0:
        raise UlogExportError(f"{run_dir}: the run log has no rows")

    head = bytearray(MAGIC + bytes([FILE_VERSION]) + struct.pack("<Q", int(t_us[0])))
    # flag bits: no compat or incompat flag (no appended data), no appended offsets
    head += _message(MSG_FLAG_BITS, bytes(16) + bytes(24))
    for topic in TOPICS:
        head += _message(MSG_FORMAT, topic.format_text().encode())
    for key, value in (("sys_name", "hitl-bridge stand-in"), ("ver_hw", "SITL"),
                       ("ver_sw", __version__), ("sys_toolchain", "hitl-bridge"),
                       ("scenario", ctx["scenario"]), ("controller", ctx["controller"])):
        head += _info(key, value)
    for msg_id, topic in enumerate(TOPICS):
        head += _message(MSG_ADD_LOGGED, struct.pack("<BH", 0, msg_id) + topic.name.encode())

    # the data section: each topic's records as (k, itemsize) bytes, merged by timestamp
    # (ties in topic order), copied into one buffer
    records: list[NDArray[np.uint8]] = []
    stamps: list[NDArray[np.uint64]] = []
    for msg_id, topic in enumerate(TOPICS):
        rows = np.arange(0, n, topic.every)
        dt = topic.dtype()
        rec = np.zeros(rows.size, dtype=dt)
        rec["_size"] = dt.itemsize - 3
        rec["_type"] = MSG_DATA[0]
        rec["_msg_id"] = msg_id
        rec["timestamp"] = t_us[rows]
        for name, v in topic.values(d, ctx).items():
            arr = np.asarray(v)
            rec[name] = arr[rows] if arr.ndim and arr.shape[0] == n else arr
        records.append(rec.view(np.uint8).reshape(rows.size, dt.itemsize))
        stamps.append(t_us[rows])
    ts = np.concatenate(stamps)
    which = np.concatenate([np.full(s.size, i) for i, s in enumerate(stamps)])
    sizes = np.array([r.shape[1] for r in records])
    order = np.lexsort((which, ts))
    offsets = np.empty(order.size, dtype=np.int64)
    offsets[order] = np.concatenate([[0], np.cumsum(sizes[which[order]])[:-1]])
    body = np.empty(int(sizes[which].sum()), dtype=np.uint8)
    start = 0
    for i, rec_bytes in enumerate(records):
        k = rec_bytes.shape[0]
        at = offsets[start:start + k]
        body[at[:, None] + np.arange(sizes[i])] = rec_bytes
        start += k

    path = Path(out) if out is not None else run_dir / "log.ulg"
    with path.open("wb") as fh:
        fh.write(head)
        fh.write(body.tobytes())
    return path


def run_export_ulog_command(args: Any) -> int:
    """``hitl-bridge export-ulog RUN_DIR [--out FILE]``."""
    import sys

    try:
        path = export_ulog(args.run_dir, args.out)
    except UlogExportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {args.out or args.run_dir}: cannot write the ULog "
              f"({exc.strerror or exc})", file=sys.stderr)
        return 2
    print(f"ulog: {path}")
    return 0
