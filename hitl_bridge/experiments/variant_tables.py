"""docs/tables.md from several ``reproduce`` reports, one per variant
(:mod:`hitl_bridge.experiments.variants`): the counts of each, the rows whose verdict changes
between them, then every variant's full tables (``scripts/tables_variants.py``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from hitl_bridge.experiments.paper_tables import METRIC_LABELS, STATE_LABELS
from hitl_bridge.experiments.reproduce import _order_str, tables_markdown


def variant_counts(ver: dict[str, Any]) -> tuple[int, int, int]:
    """(rows where the paper's ordering holds, rows where FxTDO-FxTISMC is best, rows)."""
    rows = [r for tab in ver.values() for r in tab["rows"]]
    return (sum(r["ordering_holds"] for r in rows), sum(r["proposed_best"] for r in rows),
            len(rows))


def variants_markdown(reports: Sequence[tuple[str, dict[str, Any]]]) -> str:
    """docs/tables.md from several reproduce.json reports (label, report), the first the
    main one: the counts of each, the rows whose verdict changes between them, then every
    variant's full tables."""
    lines = ["# The paper's Tables 2-7 reproduced, in every variant", "",
             "Made by `hitl-bridge reproduce` once per variant (`--reference step|shaped`, "
             "`--baselines fair|best`; the paper's model) and `scripts/tables_variants.py`. "
             "Each variant's full tables follow the summary. Order: the three controllers "
             "from best (smallest) to worst. Nothing was tuned against the paper's numbers: "
             "the gains come from `hitl-bridge tune` under the rule of "
             "[tuning.md](tuning.md), written before its results.", "",
             "| variant | paper's ordering holds | FxTDO-FxTISMC best | wall time |",
             "|---|---|---|---|"]
    for label, rep in reports:
        held, best, n = variant_counts(rep["tables"])
        wall = float(rep.get("wall_time_s") or math.nan)
        lines.append(f"| {label} | {held} of {n} | {best} of {n} | "
                     + (f"{wall:.0f} s |" if math.isfinite(wall) else "— |"))
    lines += ["", "## Rows whose verdict depends on the variant", "",
              "Each cell: does the paper's ordering hold / is FxTDO-FxTISMC the best "
              "(y/n); our ordering. Rows with the same verdicts in every variant are left "
              "out.", "",
              "| table | state | metric | " + " | ".join(lbl for lbl, _ in reports) + " |",
              "|---|---|---|" + "---|" * len(reports)]
    first = reports[0][1]["tables"]
    same = 0
    for n, tab in first.items():
        for k, row in enumerate(tab["rows"]):
            cells, verdicts_seen = [], set()
            for _, rep in reports:
                r = rep["tables"].get(n, {"rows": []})["rows"]
                if k >= len(r):
                    cells.append("—")
                    continue
                rr = r[k]
                verdicts_seen.add((rr["ordering_holds"], rr["proposed_best"]))
                cells.append(f"{'y' if rr['ordering_holds'] else 'n'}/"
                             f"{'y' if rr['proposed_best'] else 'n'} "
                             f"{_order_str(rr['our_order'])}")
            if len(verdicts_seen) == 1:
                same += 1
                continue
            lines.append(f"| {n} | {STATE_LABELS[row['state']]} | "
                         f"{METRIC_LABELS[row['metric']]} | " + " | ".join(cells) + " |")
    lines += ["", f"{same} rows have the same verdicts in every variant.", ""]
    for label, rep in reports:
        body = tables_markdown(rep["tables"], {tuple(k.split("/")): v  # type: ignore[misc]
                                               for k, v in rep.get("transitions", {}).items()},
                               (), rep.get("wall_time_s"))
        body = body.replace("\n## ", "\n### ").replace(
            "# The paper's Tables 2-7 reproduced", f"## Variant: {label}", 1)
        lines += ["", body]
    return "\n".join(lines)
