"""docs/tables.md from several ``hitl-bridge reproduce`` directories, one per variant.

    python scripts/tables_variants.py OUT.md "LABEL=DIR[+DIR...]" ["LABEL=DIR" ...]

The first is the main variant (the paper's definitions); each DIR holds a reproduce.json.
DIR+DIR2 merges the tables of two reproduce runs of one variant (e.g. ``--only 2 3 4 5 6``
and ``--only 7``), the later one's tables replacing the earlier's.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from hitl_bridge.experiments.reproduce_variants import variants_markdown


def main(argv: list[str]) -> int:
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        print("usage: tables_variants.py OUT.md LABEL=DIR [LABEL=DIR ...]", file=sys.stderr)
        return 2
    reports = []
    for arg in argv[1:]:
        label, dirs = arg.split("=", 1)
        merged: dict = {}
        for d in dirs.split("+"):
            rep = json.loads((Path(d) / "reproduce.json").read_text())
            if not merged:
                merged = rep
                continue
            merged["tables"].update(rep["tables"])
            merged["transitions"].update(rep["transitions"])
            merged["runs"] += rep["runs"]
            merged["wall_time_s"] += rep["wall_time_s"]
        merged["tables"] = dict(sorted(merged["tables"].items()))
        reports.append((label, merged))
    Path(argv[0]).write_text(variants_markdown(reports) + "\n")
    print(f"tables: {argv[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
