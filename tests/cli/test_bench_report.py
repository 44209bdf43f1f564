"""``hitl-bridge bench``'s report: the machine reference measured again at the end, and a run
whose machine changed speed in between flagged (issue 13, item 5)."""

from __future__ import annotations

import json
import sys
import types

import pytest

import hitl_bridge.bench as bench
import hitl_bridge.bench.codec as bench_codec


def _fake(monkeypatch: pytest.MonkeyPatch, start_us: float, end_us: float) -> None:
    # a benchmark module of one function, as BENCHMARKS names them ("module:function")
    monkeypatch.setitem(sys.modules, "_fake_bench", types.SimpleNamespace(figures=_figures))
    monkeypatch.setattr(bench, "BENCHMARKS", [("fake", "_fake_bench:figures")])
    monkeypatch.setitem(_FIGURES, "codec_pack_hil_sensor_pymavlink_us", start_us)
    monkeypatch.setattr(bench_codec, "machine_reference_us", lambda: end_us)


_FIGURES: dict[str, float] = {"loopback_realtime_factor": 40.0,
                              "loopback_realtime_factor_nocodec": 64.0}


def _figures() -> dict[str, float]:
    return dict(_FIGURES)


@pytest.mark.parametrize(("end_us", "warned"), [(4.7, False), (3.7, False), (6.0, True),
                                                (3.5, True)])
def test_a_drifting_machine_reference_is_reported_and_warned(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], end_us: float,
        warned: bool) -> None:
    _fake(monkeypatch, 4.5, end_us)
    assert bench.run(as_json=True) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["machine_ref_us"] == 4.5 and got["machine_ref_us_end"] == end_us
    assert got["machine_ref_drift"] == pytest.approx(end_us / 4.5, rel=1e-12)
    assert got["loopback_codec_ratio"] == pytest.approx(40.0 / 64.0, rel=1e-12)
    assert bench.run(as_json=False) == 0
    text = capsys.readouterr().out
    assert f"({end_us:.3g} us at the end)" in text
    assert ("WARNING: the machine reference moved by a factor" in text) is warned


def test_the_autopilot_benchs_timer_counts_its_calls_and_costs_less_inside_than_in_all() -> None:
    # the autopilot bench takes its timers' cost out of the stages (inside their spans) and
    # out of the step ("other"): the counts must be per stage and the probe's two figures
    # ordered (a timer adds more than it spends inside the span it times)
    from hitl_bridge.bench.autopilot import _Timer, timer_cost_ns

    timer = _Timer()
    seen: list[int] = []
    model = timer.wrap("model", seen.append)
    output = timer.wrap("output", len)
    for i in range(3):
        model(i)
    assert output([1, 2]) == 2
    assert seen == [0, 1, 2]
    assert timer.calls["model"] == 3 and timer.calls["output"] == 1
    assert timer.calls["estimator"] == 0 and timer.acc["estimator"] == 0
    assert timer.acc["model"] > 0
    added, inside = timer_cost_ns()
    assert 0.0 < added < 1e5 and inside < added  # ns (1e5: no timer costs 100 us)
