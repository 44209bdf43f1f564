"""Write time of a 300 s mission's run log: Parquet against CSV, measured in one run.

The log of the full mission is 75,001 rows x 58 columns (250 Hz x 300 s). Flying it takes
minutes; the write time depends on the rows, not on how they were flown, so this flies
``--seconds`` of the full mission (default 20 s) and tiles its rows to 75,001 (time column
continued), then writes that log as ``log.parquet`` and ``log.csv`` (best of ``--repeat``)
and reads each back. With ``--run-dir DIR`` it takes a run directory's log instead (e.g.
``runs/mission`` after ``hitl-bridge fly``). Prints one JSON object; the ratio is the figure
to compare across machines.

    .venv/bin/python scripts/bench_runlog_io.py
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.columns import COL, COLUMNS
from hitl_bridge.experiments.fly import fly_run
from hitl_bridge.experiments.runfiles import write_csv
from hitl_bridge.experiments.runlog_io import read_log, write_parquet
from hitl_bridge.experiments.runner import RunLog

ROWS = 75_001


def mission_log(seconds: float, run_dir: Path | None) -> RunLog:
    if run_dir is not None:
        d = read_log(run_dir)
        data = np.column_stack([d[c] for c in COLUMNS])
    else:
        with tempfile.TemporaryDirectory() as tmp:
            _, lg = fly_run(CONFIG_DIR / "scenarios/full_mission.yaml", tmp, codec=False,
                            duration_s=seconds, log_format=None)
        data = lg.data[: lg.n]
    reps = -(-ROWS // len(data))
    big = np.tile(data, (reps, 1))[:ROWS].copy()
    big[:, COL["t_s"]] = np.arange(ROWS) * 0.004
    return RunLog(big, ROWS)


def best(fn: object, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--run-dir", type=Path)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    lg = mission_log(a.seconds, a.run_dir)
    with tempfile.TemporaryDirectory() as tmp:
        pq, csv = Path(tmp) / "log.parquet", Path(tmp) / "log.csv"
        pq_s = best(lambda: write_parquet(lg, pq), a.repeat)
        csv_s = best(lambda: write_csv(lg, csv), 1)  # seconds each: once is enough
        pq_read = best(lambda: read_log(pq), a.repeat)
        csv_read = best(lambda: read_log(csv), 1)
        out = {"rows": ROWS, "columns": len(COLUMNS),
               "parquet_write_s": pq_s, "parquet_read_s": pq_read,
               "parquet_mb": pq.stat().st_size / 1e6,
               "csv_write_s": csv_s, "csv_read_s": csv_read, "csv_mb": csv.stat().st_size / 1e6,
               "write_ratio_csv_to_parquet": csv_s / pq_s,
               "loadavg_1min": os.getloadavg()[0]}
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
