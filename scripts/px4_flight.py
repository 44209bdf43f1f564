"""Fly the PX4 SITL test's VTOL flight once and print its figures (plant truth), for tuning.

    .venv/bin/python scripts/px4_flight.py [--params FILE] [--out DIR] [NAME=VALUE ...]

NAME=VALUE pairs are PX4 parameters given at boot on top of the .params file (as
``PX4_PARAM_<NAME>``), so a tuning can be tried before it is written into the file. The flight
and the figures are those of tests/test_px4_sitl.py (``fly_vtol_flight``); the run directory
(truth.csv, px4-1.ulg) is kept under --out.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_px4_sitl import PARAMS, PX4, fly_vtol_flight  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=PARAMS)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "px4-flight")
    ap.add_argument("overrides", nargs="*", metavar="NAME=VALUE")
    a = ap.parse_args()
    if PX4 is None:
        print("error: no PX4 SITL build found (set HITL_BRIDGE_PX4)", file=sys.stderr)
        return 2
    env = {}
    for kv in a.overrides:
        name, _, value = kv.partition("=")
        env[f"PX4_PARAM_{name}"] = value
    a.out.mkdir(parents=True, exist_ok=True)
    out, ev, figures = fly_vtol_flight(PX4, a.params, a.out, env)
    (a.out / "figures.json").write_text(json.dumps({"overrides": a.overrides, "events": ev,
                                                    "figures": figures}, indent=1))
    for k, v in figures.items():
        print(f"{k:32s} {v:8.2f}")
    print(f"run directory: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
