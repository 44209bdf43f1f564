"""A run's control-rate log on disk: Parquet (the default) or CSV, and back.

The in-memory log (:class:`~hitl_bridge.experiments.runner.RunLog`, float64 throughout, the
columns of :data:`~hitl_bridge.experiments.runner.COLUMNS`) is what metrics are computed
from; writing it is a separate, optional step.

``log.parquet`` (pyarrow, zstd): one column per name, with its unit in the field metadata
(``b"unit"``: ``deg``, ``m/s``, ``N.m``, ``1`` for a fraction, ``enum`` for a state
number, ``bool`` for a flag) and the right type for it: the flags (``armed``, ``landed``,
``on_ground``, ``allocator_saturated``) are ``bool``, the state numbers (``vtol_state``,
``mission_phase``: -1 without a mission) ``int8``, everything else ``float64``. pandas
(``pandas.read_parquet``), PlotJuggler and DuckDB read it.

``log.csv``: the CSV of :func:`hitl_bridge.experiments.runfiles.write_csv` (floats with 9
significant digits, byte-identical for identical runs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.runner import RunLog

F64 = NDArray[np.float64]
LogFormat = Literal["parquet", "csv"]
LOG_FORMATS: tuple[str, ...] = ("parquet", "csv")
#: file name of the run log per format
LOG_NAMES: dict[str, str] = {"parquet": "log.parquet", "csv": "log.csv"}

BOOL_COLUMNS = frozenset({"armed", "landed", "on_ground", "allocator_saturated"})
ENUM_COLUMNS = frozenset({"vtol_state", "mission_phase"})
#: unit suffixes of the column names, longest first (STYLE rule 6: units in the names)
_SUFFIX_UNITS: tuple[tuple[str, str], ...] = (
    ("_deg_s", "deg/s"), ("_m_s", "m/s"), ("_n_m", "N.m"), ("_deg", "deg"), ("_pa", "Pa"),
    ("_m", "m"), ("_n", "N"), ("_s", "s"), ("_v", "V"), ("_a", "A"),
)


def column_unit(name: str) -> str:
    """The unit of a log column, from its name."""
    if name in BOOL_COLUMNS:
        return "bool"
    if name in ENUM_COLUMNS:
        return "enum"
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    if name.startswith("throttle_") or name == "battery_remaining":
        return "1"
    raise KeyError(f"no unit for log column {name!r}")


#: unit of every column of the run log
UNITS: dict[str, str] = {name: column_unit(name) for name in COLUMNS}


def write_parquet(runlog: RunLog, path: str | Path,
                  metadata: dict[str, str] | None = None) -> None:
    """The recorded rows of ``runlog`` as Parquet (module doc); ``metadata``: key/value pairs
    for the file's schema (e.g. scenario, controller, seed)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = runlog.data[: runlog.n]
    arrays: list[Any] = []
    fields: list[Any] = []
    for k, name in enumerate(COLUMNS):
        col = rows[:, k]
        if name in BOOL_COLUMNS and not np.isnan(col).any():
            arr, typ = pa.array(col > 0.5, type=pa.bool_()), pa.bool_()
        elif name in ENUM_COLUMNS and not np.isnan(col).any():
            arr, typ = pa.array(col.astype(np.int8), type=pa.int8()), pa.int8()
        else:
            arr, typ = pa.array(np.ascontiguousarray(col), type=pa.float64()), pa.float64()
        arrays.append(arr)
        fields.append(pa.field(name, typ, metadata={"unit": UNITS[name]}))
    schema = pa.schema(fields, metadata={k: str(v) for k, v in (metadata or {}).items()})
    pq.write_table(pa.Table.from_arrays(arrays, schema=schema), str(path),
                   compression="zstd")


def write_log(runlog: RunLog, out_dir: str | Path, fmt: str,
              metadata: dict[str, str] | None = None) -> Path:
    """Write the log into ``out_dir`` as ``log.parquet`` or ``log.csv``; returns the path."""
    if fmt not in LOG_NAMES:
        raise ValueError(f"log format: expected one of {', '.join(LOG_FORMATS)}, got {fmt!r}")
    path = Path(out_dir) / LOG_NAMES[fmt]
    if fmt == "parquet":
        write_parquet(runlog, path, metadata)
    else:
        from hitl_bridge.experiments.runfiles import write_csv

        write_csv(runlog, path)
    return path


def read_log(path: str | Path) -> dict[str, F64]:
    """Columns of a run log (``.parquet`` or ``.csv``, or a run directory holding either,
    Parquet first) as float64 arrays."""
    p = Path(path)
    if p.is_dir():
        p = next((p / n for n in ("log.parquet", "log.csv") if (p / n).exists()),
                 p / "log.csv")
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq

        table = pq.read_table(str(p))
        return {name: np.asarray(table.column(name).to_numpy(), dtype=np.float64)
                for name in table.column_names}
    from hitl_bridge.experiments.runfiles import read_csv

    return read_csv(p)


def units_of(path: str | Path) -> dict[str, str]:
    """The units in a Parquet log's column metadata."""
    import pyarrow.parquet as pq

    schema = pq.read_schema(str(path))
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}
