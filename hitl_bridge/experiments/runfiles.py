"""A run directory's data files: the log as CSV (written whole or streamed row by row, read
back as columns) and JSON-ready copies of a summary's values."""

from __future__ import annotations

import csv
import dataclasses
import enum
import math
from pathlib import Path
from typing import Any

import numpy as np

from hitl_bridge.experiments.columns import COLUMNS
from hitl_bridge.experiments.runner import RunLog

__all__ = ["jsonable", "read_csv", "write_csv", "write_csv_rows"]


def write_csv(runlog: RunLog, path: Path) -> None:
    """The log as CSV with a header row; floats with 9 significant digits (float32-exact for
    wire values, and byte-identical for identical runs)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        write_csv_rows(w, runlog.data[: runlog.n])


def write_csv_rows(writer: Any, rows: np.ndarray) -> None:
    """Rows (n, len(COLUMNS)) in :func:`write_csv`'s format, to a ``csv.writer``."""
    for row in rows:
        writer.writerow([f"{v:.9g}" for v in row])


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's ``log.csv`` as float arrays."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name], dtype=np.float64) for name in data.dtype.names or ()}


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
