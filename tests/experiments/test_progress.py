"""Progress of the long commands: plain lines off a terminal (their content, not their
timing), a tqdm bar on one, and ``fly``'s sim-time progress ending at the run's duration."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from hitl_bridge.core.paths import CONFIG_DIR
from hitl_bridge.experiments.fly import fly
from hitl_bridge.experiments.progress import Progress

SCEN = CONFIG_DIR / "scenarios"
#: ``desc: done/total[ unit] (pct %) in N s[, ETA N s][; note]``
LINE = re.compile(r"^(?P<desc>[\w-]+): (?P<done>[\d.]+)/(?P<total>[\d.]+)(?P<unit>[ a-z]*) "
                  r"\((?P<pct>\d+) %\) in (?P<el>\d+) s(, ETA (?P<eta>\d+) s)?(; (?P<note>.*))?$")


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_off_a_terminal() -> None:
    out = io.StringIO()  # not a terminal: no carriage returns, one line per print
    notes: list[int] = []

    def note() -> str:
        notes.append(1)
        return "roll RMSE 0.5 deg"

    with Progress(4, "campaign", stream=out, every_s=0.0, initial=1) as bar:
        bar.write("seed 2: done")
        bar.update(1, note)
        bar.update(1)
        bar.update(1, "last")
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[0] == "seed 2: done"
    got = [LINE.match(ln) for ln in lines[1:]]
    assert all(got), lines
    assert [(m["done"], m["total"], m["pct"]) for m in got if m] == [
        ("2", "4", "50"), ("3", "4", "75"), ("4", "4", "100")]
    # an ETA while runs remain, none at the end; the note is made only when printed
    assert got[0] and got[0]["eta"] is not None and got[0]["note"] == "roll RMSE 0.5 deg"
    assert got[2] and got[2]["eta"] is None and got[2]["note"] == "last"
    assert len(notes) == 1
    # close() after the last line printed adds nothing
    assert len(lines) == 4


def test_plain_lines_are_throttled_and_the_last_is_printed_on_close() -> None:
    out = io.StringIO()
    bar = Progress(10.0, "fly", stream=out, every_s=3600.0, plain_unit=" s sim", precision=1)
    for _ in range(7):
        bar.update(0.5, lambda: "never shown")  # within the hour: nothing printed
    assert out.getvalue() == ""
    bar.close("stopped")  # a run stopped short of its total still says where it ended
    (m,) = [LINE.match(ln) for ln in out.getvalue().splitlines()]
    assert m is not None
    assert (m["done"], m["total"], m["unit"], m["pct"]) == ("3.5", "10.0", " s sim", "35")
    assert m["note"] == "stopped"


def test_the_end_is_printed_once() -> None:
    out = io.StringIO()
    with Progress(2, "reproduce", stream=out, every_s=3600.0) as bar:
        bar.update(1)  # throttled
        bar.update(1)  # the end: printed whatever the throttle
        bar.update(0)  # nothing new (fly's last advance after its last tick): not again
    assert out.getvalue().splitlines() == ["reproduce: 2/2 (100 %) in 0 s"]


def test_disabled_prints_nothing() -> None:
    out = io.StringIO()
    with Progress(3, "reproduce", stream=out, enabled=False, every_s=0.0) as bar:
        bar.write("x")
        bar.update(3)
    assert out.getvalue() == "" and bar.done == 3


def test_a_bar_on_a_terminal() -> None:
    out = _Tty()
    with Progress(4, "campaign", stream=out) as bar:
        bar.update(2, "half")
    text = out.getvalue()
    # tqdm redraws in place: carriage returns, the count, its percentage and the note
    assert "\r" in text and "2/4" in text and "50%" in text and "half" in text
    out = _Tty()
    with Progress(300.0, "full_mission", stream=out, unit="s", plain_unit=" s sim",
                  precision=1) as bar:
        bar.update(12.0, "MC")
    assert "12.0/300.0 s sim" in out.getvalue() and "4%" in out.getvalue()


def test_fly_progress_counts_sim_seconds(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    summary = fly(SCEN / "step_rw_clean.yaml", tmp_path / "run", duration_s=2.0,
                  progress=True, log_format=None, tlog=False)
    err = capsys.readouterr().err  # pytest's capture is not a terminal: plain lines
    lines = [m for m in (LINE.match(ln) for ln in err.splitlines()) if m]
    assert lines, err
    assert all(m["desc"] == "step_rw_clean" and m["unit"] == " s sim" for m in lines)
    done = [float(m["done"]) for m in lines]
    assert done == sorted(done)
    last = lines[-1]
    # the last line is the run's end: its sim time flown, to the 0.1 s the line shows
    assert float(last["done"]) == pytest.approx(summary["sim_time_s"], abs=0.051)
    assert float(last["total"]) == 2.0 and last["pct"] == "100"
    assert last["note"] is not None and "alt " in last["note"] and "battery" in last["note"]
