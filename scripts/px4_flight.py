"""Fly the PX4 SITL test's VTOL flight once and print its figures (plant truth), for tuning.

    .venv/bin/python scripts/px4_flight.py [--params FILE] [--out DIR] [NAME=VALUE ...]

NAME=VALUE pairs are PX4 parameters that replace or extend the .params file's (a copy with them
merged, ``params.params`` of --out, is what PX4 gets: the bridge gives PX4 the file's values as
``PX4_PARAM_<NAME>`` over any set in its environment), so a tuning can be tried before it is
written into the file. A new name is REAL32 unless its value is written as an integer. The flight
and the figures are those of tests/bridge/test_px4_sitl.py (``fly_vtol_flight``); the run directory
(truth.csv, px4-1.ulg) is kept under --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "bridge")]

from test_px4_sitl import PARAMS, PX4, fly_vtol_flight  # noqa: E402

from hitl_bridge.bridge.px4_params import (  # noqa: E402
    Px4Param,
    format_param_file,
    read_param_file,
)
from hitl_bridge.mavlink.param_store import ParamType  # noqa: E402


def merged(params: list[Px4Param], overrides: list[str]) -> list[Px4Param]:
    """``params`` with NAME=VALUE ``overrides`` replacing values or appended."""
    by_name = {p.name: p for p in params}
    for kv in overrides:
        name, _, text = kv.partition("=")
        old = by_name.get(name)
        is_int = old.type is ParamType.INT32 if old else text.lstrip("-").isdigit()
        by_name[name] = (Px4Param(name, int(text), ParamType.INT32) if is_int
                         else Px4Param(name, float(text), ParamType.REAL32))
    return list(by_name.values())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=PARAMS)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "px4-flight")
    ap.add_argument("overrides", nargs="*", metavar="NAME=VALUE")
    a = ap.parse_args()
    if PX4 is None:
        print("error: no PX4 SITL build found (set HITL_BRIDGE_PX4)", file=sys.stderr)
        return 2
    a.out.mkdir(parents=True, exist_ok=True)
    params = a.out / "params.params"
    params.write_text(format_param_file(merged(read_param_file(a.params), a.overrides),
                                        header=[f"{a.params} with {' '.join(a.overrides)}"]))
    out, ev, figures = fly_vtol_flight(PX4, params, a.out)
    (a.out / "figures.json").write_text(json.dumps({"overrides": a.overrides, "events": ev,
                                                    "figures": figures}, indent=1))
    for k, v in figures.items():
        print(f"{k:32s} {v:8.2f}")
    print(f"run directory: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
