"""The bit-for-bit fingerprint of a tree: the actuator and state SHA-256 of the runs a
restructuring or a speed change must not alter.

* ``hitl-bridge fly`` of the paper's full mission and the four step scenarios
  (``step_{rw,fw}_{clean,disturbed}``), each with its own seed, without figures;
* the two-process TCP recipe of ``tests/bridge/test_lockstep_processes.py`` (``hitl-bridge
  sitl`` + ``hitl-bridge autopilot --hover 5``, seed 3, 10 s) with ``--estimator ideal`` and
  ``--estimator sensors``.

It prints one JSON object ``{run: {"actuator_sha256": ..., "state_sha256": ...}}``; with
``--compare FILE`` (a JSON file this script wrote on another tree) it also prints each run that
differs and exits 1 if any does, 0 if all are equal.

    .venv/bin/python scripts/run_hashes.py > before.json       # on the old tree
    .venv/bin/python scripts/run_hashes.py --compare before.json  # on the new one

The hashes are the ones ``summary.json`` and the sitl summary report; they depend on the
numerics only, not on the machine's speed (the two-process runs hold tick 0 until the
autopilot answers it).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hitl_bridge.experiments.loopback import run_two_processes  # noqa: E402

FLY = ("full_mission", "step_rw_clean", "step_fw_clean", "step_rw_disturbed",
       "step_fw_disturbed")
TWO_PROCESS = ("ideal", "sensors")
KEYS = ("actuator_sha256", "state_sha256")


def fly(name: str, out: Path) -> dict[str, str]:
    p = subprocess.run([sys.executable, "-m", "hitl_bridge", "fly",
                        str(ROOT / "configs" / "scenarios" / f"{name}.yaml"), "--out",
                        str(out), "--no-figures"], cwd=ROOT, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"run_hashes: fly {name} exited {p.returncode}: "
                         f"{p.stderr.strip().splitlines()[-1:]}")
    link = json.loads((out / "summary.json").read_text())["link"]
    return {k: link[k] for k in KEYS}


def two_process(estimator: str, workdir: Path) -> dict[str, str]:
    workdir.mkdir()
    got = run_two_processes(3, 10.0, workdir=workdir,
                            autopilot_args=["--hover", "5", "--estimator", estimator])
    return {k: got[k] for k in KEYS}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--compare", type=Path, metavar="FILE",
                    help="a JSON file of this script from another tree: report what differs")
    args = ap.parse_args(argv)
    hashes: dict[str, dict[str, str]] = {}
    with tempfile.TemporaryDirectory(prefix="hitl-hashes-") as tmp:
        for name in FLY:
            hashes[f"fly:{name}"] = fly(name, Path(tmp) / name)
        for est in TWO_PROCESS:
            hashes[f"two_process:{est}"] = two_process(est, Path(tmp) / f"tcp_{est}")
    print(json.dumps(hashes, indent=1))
    if args.compare is None:
        return 0
    ref = json.loads(args.compare.read_text())
    differ = [run for run in sorted(set(ref) | set(hashes)) if ref.get(run) != hashes.get(run)]
    for run in differ:
        print(f"differs: {run}: {ref.get(run)} -> {hashes.get(run)}", file=sys.stderr)
    print(f"{len(hashes) - len(differ)} of {len(hashes)} runs equal to {args.compare}",
          file=sys.stderr)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
