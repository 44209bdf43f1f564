"""Run the test suite on a machine made slow on purpose, several times, and report each run.

A test that asserts a count, a hash or a duration must hold however fast the machine is; this
script proves it the only way that convinces: it runs the README's test command (in the existing
``.venv``) while

* ``--hogs N`` processes spin on the CPU (default: one per core, so the tests get about half of
  each core), and/or
* ``--slow-plant-us U`` makes every ``Plant.step`` of every Python process the tests start
  (the in-process loopbacks, ``hitl-bridge sitl``/``fly`` subprocesses) busy-wait U µs more
  (a ``sitecustomize`` on ``PYTHONPATH`` wraps the method when ``hitl_bridge.sim.plant`` is
  first imported; nothing in the package changes),

``--runs R`` times, and prints one line per run (exit code, wall time, pytest's last line) and
a final verdict. Exit code 0 only if every run passed.

    .venv/bin/python scripts/stress_suite.py --hogs 2 --runs 3
    .venv/bin/python scripts/stress_suite.py --hogs 0 --slow-plant-us 150 --runs 3
    .venv/bin/python scripts/stress_suite.py --runs 1 -- tests/bridge/test_lockstep_processes.py
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SITECUSTOMIZE = r'''
# Written by scripts/stress_suite.py: slows hitl_bridge.sim.plant.Plant.step by
# $HITL_BRIDGE_SLOW_PLANT_US of busy waiting, in every Python process of the test run.
import importlib.abc, importlib.machinery, os, sys, time

_US = float(os.environ.get("HITL_BRIDGE_SLOW_PLANT_US", "0") or 0)


def _slow(module):
    cls = module.Plant
    step = cls.step

    def slow_step(self, u):
        t_end = time.perf_counter() + _US * 1e-6
        step(self, u)
        while time.perf_counter() < t_end:
            pass

    cls.step = slow_step


class _Finder(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "hitl_bridge.sim.plant":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_and_slow(module):
            exec_module(module)
            _slow(module)

        spec.loader.exec_module = exec_and_slow
        return spec


if _US > 0:
    sys.meta_path.insert(0, _Finder())
'''


def _spin() -> None:
    while True:
        pass


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hogs", type=int, default=os.cpu_count() or 2, metavar="N",
                    help="CPU-spinning processes during the runs (default: one per core)")
    ap.add_argument("--slow-plant-us", type=float, default=0.0, metavar="U",
                    help="extra busy-wait per plant step, in µs (default 0)")
    ap.add_argument("--runs", type=int, default=3, metavar="R")
    ap.add_argument("--json", metavar="PATH", help="write the runs' results here")
    ap.add_argument("--log-dir", metavar="DIR",
                    help="keep each run's whole pytest output here (run-N.txt), so that a "
                         "failure under load can be read afterwards")
    ap.add_argument("pytest_args", nargs="*", help="after --: passed to pytest")
    args = ap.parse_args(argv)
    if args.hogs < 0 or args.runs < 1 or not args.slow_plant_us >= 0:
        ap.error("--hogs >= 0, --runs >= 1, --slow-plant-us >= 0")
    python = ROOT / ".venv" / "bin" / "python"
    if not python.exists():
        ap.error(f"{python} not found: run the README's test command once first")
    env = dict(os.environ)
    site_dir = tempfile.mkdtemp(prefix="stress-site-")
    if args.slow_plant_us > 0:
        Path(site_dir, "sitecustomize.py").write_text(SITECUSTOMIZE)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (site_dir, env.get("PYTHONPATH")) if p)
        env["HITL_BRIDGE_SLOW_PLANT_US"] = repr(args.slow_plant_us)
    hogs = [mp.Process(target=_spin, daemon=True) for _ in range(args.hogs)]
    for h in hogs:
        h.start()
    results = []
    try:
        for i in range(args.runs):
            t0 = time.monotonic()
            p = subprocess.run([str(python), "-m", "pytest", "-p", "no:cacheprovider",
                                *args.pytest_args], cwd=ROOT, env=env, capture_output=True,
                               text=True)
            wall = time.monotonic() - t0
            if args.log_dir:
                Path(args.log_dir).mkdir(parents=True, exist_ok=True)
                Path(args.log_dir, f"run-{i + 1}.txt").write_text(p.stdout + p.stderr)
            lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
            last = lines[-1] if lines else "(no output)"
            failed = [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
            results.append({"run": i + 1, "returncode": p.returncode, "wall_s": round(wall, 1),
                            "last_line": last, "failed": failed})
            print(f"run {i + 1}/{args.runs}: exit {p.returncode}, {wall:.0f} s wall, {last}",
                  flush=True)
            for ln in failed:
                print(f"  {ln}", flush=True)
    finally:
        for h in hogs:
            h.terminate()
            h.join(5)
    ok = all(r["returncode"] == 0 for r in results)
    print(f"stress: {sum(r['returncode'] == 0 for r in results)}/{len(results)} runs green "
          f"with {args.hogs} CPU hog(s) on {os.cpu_count()} cores and plant steps slowed by "
          f"{args.slow_plant_us:g} µs", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"hogs": args.hogs, "slow_plant_us": args.slow_plant_us,
             "cores": os.cpu_count(), "runs": results}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
