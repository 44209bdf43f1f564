"""``reproduce`` in more than one variant (:mod:`hitl_bridge.experiments.variants`, issue 11).

* ``hitl-bridge reproduce`` (:func:`run_reproduce_command`): the main tables in the chosen
  reference definition (default the paper's, ``step``), then a **second set**: Tables 2-5
  flown again with the other definition, into ``DIR/second_<definition>/`` (a reproduce
  directory of its own). ``DIR/tables.md`` gets a section comparing the two (the counts and
  the rows whose verdict changes) and the second set's tables; ``DIR/reproduce.json`` a
  ``second_set`` entry. The step tables are where the definition decides the cells (the
  missions track a continuous reference, so they are flown once).
* :func:`variants_markdown`: docs/tables.md from several reproduce reports, one per variant
  (``scripts/tables_variants.py``): the counts of each, the rows whose verdict changes between
  them, then every variant's full tables.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from hitl_bridge.experiments import reproduce as rp
from hitl_bridge.experiments.paper_tables import METRIC_LABELS, STATE_LABELS
from hitl_bridge.experiments.reproduce import _order_str, tables_markdown
from hitl_bridge.experiments.runfiles import jsonable
from hitl_bridge.experiments.variants import Variant

#: the tables a second reference definition is flown for: the 3 deg steps
SECOND_SET_TABLES = (2, 3, 4, 5)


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
             "Made by `hitl-bridge reproduce` (each run's main set and its second set with "
             "the other `--reference`; `--baselines fair|best`; the paper's model) and "
             "`scripts/tables_variants.py`. "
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
    lines += ["", "## Rows whose verdict depends on the variant", ""]
    lines += changed_rows_markdown(reports)
    for label, rep in reports:
        body = tables_markdown(rep["tables"], {tuple(k.split("/")): v  # type: ignore[misc]
                                               for k, v in rep.get("transitions", {}).items()},
                               (), rep.get("wall_time_s"))
        body = body.replace("\n## ", "\n### ").replace(
            "# The paper's Tables 2-7 reproduced", f"## Variant: {label}", 1)
        lines += ["", body]
    return "\n".join(lines)


def changed_rows_markdown(reports: Sequence[tuple[str, dict[str, Any]]]) -> list[str]:
    """The rows of the first report's tables whose verdicts (ordering holds, FxTDO-FxTISMC
    best) differ between the reports, with each report's ordering; then how many are the
    same."""
    lines = ["Each cell: does the paper's ordering hold / is FxTDO-FxTISMC the best "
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
            if "—" in cells:  # a table not flown in every variant: no comparison
                continue
            if len(verdicts_seen) == 1:
                same += 1
                continue
            lines.append(f"| {n} | {STATE_LABELS[row['state']]} | "
                         f"{METRIC_LABELS[row['metric']]} | " + " | ".join(cells) + " |")
    return lines + ["", f"{same} rows (of the tables flown in every variant) have the same "
                        "verdicts in every variant.", ""]


# ---------------------------------------------------------------------- the second set
def other_definition(reference: str | None) -> str:
    """The reference definition that is not ``reference`` (None: the scenarios', step)."""
    return "step" if reference == "shaped" else "shaped"


def second_request(out: str | Path, only: Iterable[int] | None, variant: Variant
                   ) -> rp.SetRequest | None:
    """The second set of a main set in ``variant`` (module doc): Tables 2-5 (those of
    ``only``) with the other reference definition, into ``out/second_<definition>/``; None
    if no step table was chosen."""
    tables = tuple(n for n in (sorted(set(only)) if only else SECOND_SET_TABLES)
                   if n in SECOND_SET_TABLES)
    if not tables:
        return None
    definition = other_definition(variant.reference)
    second = Variant(reference=definition, model=variant.model, baselines=variant.baselines,
                     tune_file=variant.tune_file)
    return rp.SetRequest(Path(out) / f"second_{definition}", tables, second, px4=False,
                         label=" (second set)")


def write_second_set(out: str | Path, main: dict[str, Any], variant: Variant,
                     req: rp.SetRequest, rep: dict[str, Any]) -> dict[str, Any]:
    """The second set's report (``req`` flown, ``rep`` its reproduce.json) appended to the
    main set's ``out/tables.md`` (the comparison and its tables) and ``out/reproduce.json``
    (``second_set``); returns that entry. ``main``: the main set's report, ``variant`` its
    variant."""
    out = Path(out)
    sub, second = req.out, req.variant
    definition = second.reference or "step"
    tables = list(req.only or SECOND_SET_TABLES)
    main_steps = {n: t for n, t in main["tables"].items() if int(n) in tables}
    label_main = f"main: {variant.label()}"
    label_second = f"second set: {second.label()}"
    pair = [(label_main, {"tables": main_steps}), (label_second, rep)]
    lines = [f"## Second set: Tables {', '.join(map(str, tables))} with the {definition} "
             "reference", "",
             f"The same runs with e1 taken against the {_definition_text(definition)}; "
             f"`{sub.name}/` holds its runs, figures and reproduce.json.", "",
             "| set | paper's ordering holds | FxTDO-FxTISMC best |", "|---|---|---|"]
    for label, r in pair:
        held, best, n = variant_counts(r["tables"])
        lines.append(f"| {label} | {held} of {n} | {best} of {n} |")
    lines += ["", "### Rows whose verdict depends on the reference definition", ""]
    lines += changed_rows_markdown(pair)
    body = tables_markdown(rep["tables"], None, rep["runs"], rep.get("wall_time_s"),
                           variant=second.label())
    body = body.replace("\n## ", "\n### ").replace(
        "# The paper's Tables 2-7 reproduced", "### The second set's tables", 1)
    with (out / "tables.md").open("a") as fh:
        fh.write("\n\n" + "\n".join(lines) + "\n" + body)
    held, best, n = variant_counts(rep["tables"])
    entry = {"reference": definition, "dir": str(sub), "tables": rep["tables"],
             "ordering_holds": held, "proposed_best": best, "rows": n,
             "wall_time_s": rep["wall_time_s"], "failed": rep["failed"]}
    report = json.loads((out / "reproduce.json").read_text())
    report["second_set"] = entry
    (out / "reproduce.json").write_text(json.dumps(jsonable(report), indent=2) + "\n")
    return entry


def _definition_text(definition: str) -> str:
    return ("raw step (the paper's e1 = Theta - Theta_d; the differentiator supplies the "
            "derivatives only)" if definition == "step"
            else "tracking differentiator's smoothed Theta_d")


def run_reproduce_command(args: Any) -> int:
    """``hitl-bridge reproduce``: the main tables and, unless ``--no-second-set``, the second
    set, flown together on one engine (:func:`hitl_bridge.experiments.reproduce.
    reproduce_sets`), then the second set's report. Exit 0 if every run flew, 1 if one
    failed, 2 for bad input."""
    main = rp.main_request(args)
    second = (None if getattr(args, "no_second_set", False)
              else second_request(args.out, args.only, main.variant))
    rc, reports = rp.run_sets_command(args, [main] + ([second] if second else []))
    if rc == 2 or second is None:
        return rc
    entry = write_second_set(args.out, reports[0], main.variant, second, reports[1])
    print(f"second set ({entry['reference']}): {Path(args.out) / 'tables.md'} "
          f"({entry['wall_time_s']:.1f} s)")
    return 1 if rc == 1 or entry["failed"] else rc
