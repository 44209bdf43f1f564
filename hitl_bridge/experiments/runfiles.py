"""A run directory's data files: the log as CSV (written whole or streamed row by row, read
back as columns) and JSON-ready copies of a summary's values."""

from __future__ import annotations

import csv
import dataclasses
import enum
import math
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.runner import RunLog

__all__ = ["jsonable", "read_csv", "write_csv", "write_csv_rows"]


def write_csv(runlog: RunLog, path: Path) -> None:
    """The log as CSV with a header row; floats with 9 significant digits (float32-exact for
    wire values, and byte-identical for identical runs)."""
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerow(COLUMNS)
        write_csv_rows(fh, runlog.data[: runlog.n])


def write_csv_rows(fh: TextIO, rows: np.ndarray) -> None:
    """Rows (n, k) in :func:`write_csv`'s format to a text stream opened with
    ``newline=""``: the bytes ``csv.writer`` writes for ``[f"{v:.9g}" for v in row]``
    (comma-separated, ``\\r\\n`` after each row; a number never needs quoting), formatted a
    row at a time by one ``str.format`` instead of a field at a time (2.6x faster: a 300 s
    run's 75,000 rows took 5.1 s of CPU, now 1.9 s)."""
    if rows.shape[0] == 0:
        return
    line = ",".join(["{:.9g}"] * rows.shape[1]) + "\r\n"
    fmt = line.format
    fh.write("".join([fmt(*row) for row in rows.tolist()]))


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``log.csv`` as float arrays: the header row names them, the values
    are parsed by numpy's C reader (``numpy.loadtxt``, correctly rounded: the same float64s
    as ``numpy.genfromtxt``, which took 3x longer for a 300 s run's 75,000 rows)."""
    with Path(path).open() as fh:
        names = fh.readline().rstrip("\n").split(",")
        data = np.loadtxt(fh, delimiter=",", dtype=np.float64, ndmin=2)
    if data.shape[0] == 0:
        data = np.empty((0, len(names)))
    if data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} values a row under {len(names)} names")
    return {name: data[:, k].copy() for k, name in enumerate(names)}


def jsonable(obj: Any) -> Any:
    """A JSON-ready copy: dataclasses and dicts as objects, enums as values, numpy scalars as
    numbers, NaN as null and an infinity as "inf" or "-inf"."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, enum.Enum):
        return obj.value
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, np.floating | np.integer):
        return jsonable(obj.item())
    return obj
