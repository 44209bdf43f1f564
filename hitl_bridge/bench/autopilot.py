"""Benchmark of one full stand-in autopilot step, and where its time goes.

``autopilot_step_us``: median microseconds of :meth:`StandInAutopilot.step` followed by
:meth:`StandInAutopilot.controls` (estimator, commander, modes and outer loops, attitude law,
allocation, conversion to PX4's normalized channels: what the MAVLink peer runs per
HIL_SENSOR) with the sensor estimator, over a realistic sequence: the closed loop on the plant
(called directly, no MAVLink) for the paper's 3 deg step in RW hover and in FW cruise, 10 s
each at 250 Hz; only the autopilot's calls are timed. ``autopilot_step_us_ideal``: the same
with the ideal (ground-truth) estimator. ``_rw`` / ``_fw``: each segment alone (sensors).

``autopilot_stage_us_<stage>``: the median per tick of each named stage, measured in a
separate, instrumented pass over the same ticks (best of ``repeats`` passes by their median
tick, as the plain step is), less the timer's own cost inside its span
(``estimator``, ``guidance``, ``attitude``, ``allocation``, ``model`` (ISA density and the
aerodynamic-moment estimate NDI uses), ``output`` (the allocator's shortfall B u - M_c,
throttle conversion and the channel map)); ``other`` = ``autopilot_step_us`` less the named
stages' medians: the rest (commander, land detector, failsafe checks, AttitudeInput,
finiteness check), the uninstrumented step's own glue.
``autopilot_wrapper_ratio``: ``autopilot_step_us`` over the sum of the named stages' medians:
what the autopilot's glue costs on top of its stages (1.0: none).

The timers are not the autopilot's glue: each wrapped call costs
``autopilot_timer_ns_per_call`` (a probe, best of five), ``autopilot_timer_ns_inside`` of it
inside the span it times, ``autopilot_timer_calls_per_tick`` calls a tick (8), and the
instrumented tick runs slower than the plain one by ``autopilot_timer_us_per_tick`` (the
medians' difference, same ticks). The pass as measured
is kept: ``autopilot_stage_us_other_instrumented`` (instrumented tick less the stages, timers
included) and ``autopilot_wrapper_ratio_instrumented`` (the instrumented tick over the time
inside the stages), the definition of these keys before the timers were taken out.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

from hitl_bridge.autopilot import autopilot as autopilot_module
from hitl_bridge.autopilot.autopilot import StandInAutopilot
from hitl_bridge.experiments.runner import build
from hitl_bridge.experiments.scenario import load_scenario

SEGMENTS = {"rw": "configs/scenarios/step_rw_clean.yaml",
            "fw": "configs/scenarios/step_fw_clean.yaml"}
SEGMENT_S = 10.0
#: module-level functions of the autopilot timed as a stage, where present
MODULE_FUNCTIONS = {"isa": "model", "aero_moment_estimate": "model",
                    "allocation_outputs": "output"}
STAGES = ("estimator", "guidance", "attitude", "allocation", "model", "output", "other")


class _Timer:
    """Accumulates perf_counter_ns around wrapped callables, per stage, per tick."""

    def __init__(self) -> None:
        self.acc = dict.fromkeys(STAGES, 0)
        #: timed calls per stage (since the counts were last zeroed)
        self.calls = dict.fromkeys(STAGES, 0)

    def wrap(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        acc = self.acc
        calls = self.calls
        clock = time.perf_counter_ns

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                acc[stage] += clock() - t0
                calls[stage] += 1

        return timed


def timer_cost_ns() -> tuple[float, float]:
    """(what one timed call adds in all, the part of it inside the span it times), ns: a
    function of one argument called bare and through :meth:`_Timer.wrap`, each figure the
    least of five runs on its own (a disturbed run can only read high)."""

    def f(x: int) -> int:
        return x

    timer = _Timer()
    timed = timer.wrap("other", f)
    clock = time.perf_counter_ns
    n = 100_000
    bare = whole = inside = float("inf")
    for _ in range(5):
        timer.acc["other"] = 0
        t0 = clock()
        for _ in range(n):
            f(1)
        bare = min(bare, (clock() - t0) / n)
        t0 = clock()
        for _ in range(n):
            timed(1)
        whole = min(whole, (clock() - t0) / n)
        inside = min(inside, timer.acc["other"] / n)
    return whole - bare, inside - bare


def _instrument(ap: StandInAutopilot, timer: _Timer) -> None:
    """Wrap the stages of ``ap`` (instance attributes, the module's model functions)."""
    if ap.estimator is not None:
        ap.estimator.update = timer.wrap("estimator", ap.estimator.update)  # type: ignore[method-assign]
    if ap.ideal is not None:
        ap.ideal.update_truth = timer.wrap("estimator", ap.ideal.update_truth)  # type: ignore[method-assign]
    ap.guidance.step = timer.wrap("guidance", ap.guidance.step)  # type: ignore[method-assign]
    ap.attitude.step = timer.wrap("attitude", ap.attitude.step)  # type: ignore[method-assign]
    ap.allocator.solve = timer.wrap("allocation", ap.allocator.solve)  # type: ignore[method-assign]
    ap.allocator.lift_throttles = timer.wrap(  # type: ignore[method-assign]
        "output", ap.allocator.lift_throttles)
    ap.allocator.pusher_throttle = timer.wrap(  # type: ignore[method-assign]
        "output", ap.allocator.pusher_throttle)
    ap.channel_map.encode_actuators = timer.wrap(  # type: ignore[method-assign]
        "output", ap.channel_map.encode_actuators)


def _fly(segment: str, estimator: Literal["sensors", "ideal"], seconds: float,
         timer: _Timer | None = None) -> tuple[list[int], dict[str, list[int]]]:
    """Closed loop of one segment; (ns per autopilot tick, per-stage ns per tick and, under
    ``n_<stage>``, the stage's timed calls per tick)."""
    sc = dataclasses.replace(load_scenario(SEGMENTS[segment]), estimator=estimator)
    run = build(sc)
    plant, ap = run.plant, run.autopilot
    if timer is not None:
        _instrument(ap, timer)
    n = int(round(seconds * run.sim.physics_rate_hz))
    clock = time.perf_counter_ns
    ticks: list[int] = []
    stages: dict[str, list[int]] = {s: [] for s in STAGES}
    calls: dict[str, list[int]] = {s: [] for s in STAGES}
    for _ in range(n):
        frame = plant.sample_sensors()
        truth = plant.truth()
        if timer is not None:
            for s in STAGES:
                timer.acc[s] = 0
                timer.calls[s] = 0
        t0 = clock()
        u = ap.step(plant.time_us, frame, truth)
        if ap.armed:
            ap.controls()
        dt = clock() - t0
        ticks.append(dt)
        if timer is not None:
            inner = sum(timer.acc[s] for s in STAGES)
            timer.acc["other"] = dt - inner
            for s in STAGES:
                stages[s].append(timer.acc[s])
                calls[s].append(timer.calls[s])
        plant.step(u)
    stages.update({f"n_{s}": calls[s] for s in STAGES})  # timed calls per tick
    return ticks, stages


def _median_us(ns: list[int]) -> float:
    return float(np.median(np.asarray(ns, dtype=np.float64))) * 1e-3


def run(repeats: int = 2) -> dict[str, float | int]:
    """The figures of the module doc (best of ``repeats`` medians: the box is shared)."""
    saved = {name: getattr(autopilot_module, name) for name in MODULE_FUNCTIONS
             if hasattr(autopilot_module, name)}
    figures: dict[str, float | int] = {}
    for seg in SEGMENTS:  # compile / load the kernels
        for est in ("sensors", "ideal"):
            _fly(seg, est, 0.2)
    estimators: tuple[tuple[Literal["sensors", "ideal"], str], ...] = (
        ("sensors", "autopilot_step_us"), ("ideal", "autopilot_step_us_ideal"))
    for est, key in estimators:
        best: dict[str, float] = {}
        all_ticks: list[int] = []
        for _ in range(repeats):
            per_seg = {seg: _fly(seg, est, SEGMENT_S)[0] for seg in SEGMENTS}
            ticks = [t for seg in SEGMENTS for t in per_seg[seg]]
            med = _median_us(ticks)
            if med < best.get("all", float("inf")):
                best["all"] = med
                all_ticks = ticks
            for seg, t in per_seg.items():
                best[seg] = min(best.get(seg, float("inf")), _median_us(t))
        figures[key] = best["all"]
        figures[f"{key}_p99"] = float(np.percentile(np.asarray(all_ticks, float), 99)) * 1e-3
        if est == "sensors":
            for seg in SEGMENTS:
                figures[f"{key}_{seg}"] = best[seg]
    timer = _Timer()
    for name, fn in saved.items():
        setattr(autopilot_module, name, timer.wrap(MODULE_FUNCTIONS[name], fn))
    passes: list[tuple[list[int], dict[str, list[int]]]] = []
    try:
        for _ in range(repeats):  # as the plain step: the best pass counts (a shared box)
            stages: dict[str, list[int]] = {}
            timed_ticks: list[int] = []
            for seg in SEGMENTS:
                tk, st = _fly(seg, "sensors", SEGMENT_S, timer)
                timed_ticks += tk
                for key, values in st.items():
                    stages.setdefault(key, []).extend(values)
            passes.append((timed_ticks, stages))
    finally:
        for name, fn in saved.items():
            setattr(autopilot_module, name, fn)
    timed_ticks, stages = min(passes, key=lambda p: _median_us(p[0]))
    added_ns, inside_ns = timer_cost_ns()
    figures["autopilot_timer_ns_per_call"] = added_ns
    figures["autopilot_timer_ns_inside"] = inside_ns
    named = STAGES[:-1]
    figures["autopilot_timer_calls_per_tick"] = float(
        np.mean(np.sum([stages[f"n_{s}"] for s in named], axis=0)))
    for s in named:  # each stage less what its own timers spent inside their spans
        net = np.asarray(stages[s], float) - inside_ns * np.asarray(stages[f"n_{s}"], float)
        figures[f"autopilot_stage_us_{s}"] = float(np.median(net)) * 1e-3
    step = float(figures["autopilot_step_us"])
    inside = sum(float(figures[f"autopilot_stage_us_{s}"]) for s in named)
    figures["autopilot_stage_us_other"] = step - inside
    figures["autopilot_wrapper_ratio"] = step / inside
    # the instrumented pass as it was measured: the timers' cost lands in "other"
    figures["autopilot_stage_us_other_instrumented"] = _median_us(stages["other"])
    total = [sum(stages[s][i] for s in STAGES) for i in range(len(stages["other"]))]
    staged = [t - o for t, o in zip(total, stages["other"], strict=True)]
    figures["autopilot_wrapper_ratio_instrumented"] = _median_us(total) / _median_us(staged)
    figures["autopilot_timer_us_per_tick"] = _median_us(timed_ticks) - step
    return figures
