"""Benchmarks: ``hitl-bridge bench`` prints their figures, ``--json`` one JSON object.

Each entry is ``(name, "module:function")``; the function takes no arguments and returns a
dict of figures (float or int) whose keys are stable contracts for other tools. Add yours to
:data:`BENCHMARKS`. Imports are lazy so that one broken benchmark names itself. After the
benchmarks, :func:`derived` adds the ratios of :data:`RATIOS` (and ``machine_ref_us``) and the
text output lists every ratio with its goal. When the codec benchmark ran, the machine
reference is measured once more at the end (``machine_ref_us_end``, ``machine_ref_drift`` =
end / start), and a drift outside :data:`DRIFT_OK` is warned: the machine changed under the
run.
"""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable

BENCHMARKS: list[tuple[str, str]] = [
    ("codec", "hitl_bridge.bench.codec:run"),
    ("plant", "hitl_bridge.bench.plant:run"),
    ("allocator", "hitl_bridge.bench.allocation:run"),
    ("sensors", "hitl_bridge.bench.sim_io:bench_sensors"),
    ("wind", "hitl_bridge.bench.sim_io:bench_wind"),
    ("estimator", "hitl_bridge.bench.estimator:run"),
    ("attitude", "hitl_bridge.bench.attitude:run"),
    ("autopilot", "hitl_bridge.bench.autopilot:run"),
    ("loopback", "hitl_bridge.bench.loopback:run_loopback_bench"),
    ("realtime", "hitl_bridge.bench.loopback:run_realtime_bench"),
    ("px4", "hitl_bridge.bench.px4:run"),  # needs a PX4 SITL build; else no figures
]


#: (ratio key, numerator key, denominator key, goal, what it says): computed after the
#: benchmarks when both figures were measured in this run, so that a reader on any machine
#: judges the ratio, not an absolute time from somebody else's machine
RATIOS: list[tuple[str, str, str, str, str]] = [
    ("loopback_codec_ratio", "loopback_realtime_factor", "loopback_realtime_factor_nocodec",
     ">= 0.8", "closed loop with the MAVLink codec / without (ideal estimator)"),
    ("loopback_codec_ratio_sensor_estimator", "loopback_realtime_factor_sensor_estimator",
     "loopback_realtime_factor_nocodec_sensor_estimator", ">= 0.8",
     "the same with the sensor estimator"),
    ("codec_pack_hil_sensor_ratio_to_pymavlink", "codec_pack_hil_sensor_us",
     "codec_pack_hil_sensor_pymavlink_us", "< 1", "our HIL_SENSOR pack+frame / pymavlink's"),
    *((f"codec_pack_{m}_ratio_to_pymavlink", f"codec_pack_{m}_us",
       f"codec_pack_{m}_pymavlink_us", "< 1",
       f"our {m.upper()} pack+frame / pymavlink's message built and packed")
      for m in ("hil_gps", "hil_state_quaternion", "hil_actuator_controls", "battery_status")),
    ("loopback_step_in_machine_ref", "loopback_us_per_step", "machine_ref_us", "",
     "one loopback step in units of the machine reference"),
    ("autopilot_step_in_machine_ref", "autopilot_step_us", "machine_ref_us", "",
     "one autopilot step in units of the machine reference"),
    ("plant_step_in_machine_ref", "plant_step_us", "machine_ref_us", "",
     "one plant step with sensors in units of the machine reference"),
]
#: ratios a benchmark reports itself: (key, goal, what it says)
OWN_RATIOS: list[tuple[str, str, str]] = [
    ("plant_wrapper_ratio", "<= 1.5", "Plant.step / its compiled physics kernel"),
    ("plant_wrapper_ratio_tick", "<= 1.5",
     "Plant.step / the compiled call it makes (wind, physics, battery)"),
    ("autopilot_wrapper_ratio", "<= 1.5",
     "autopilot step / the time inside its stages (the timers' own cost taken out)"),
    ("autopilot_wrapper_ratio_instrumented", "",
     "the instrumented tick / the time inside its stages (timers included)"),
    ("px4_lockstep_ratio_to_bare", ">= 0.9", "the bridge against PX4 / a bare peer"),
]


#: ``machine_ref_drift`` (the reference at the end over the one at the start) within which a
#: run counts as undisturbed: the reference's own spread between quiet runs is about 5 %
DRIFT_OK = (0.8, 1.25)


def derived(figures: dict[str, float | int]) -> dict[str, float]:
    """The ratios of :data:`RATIOS` whose two figures are in ``figures``, and
    ``machine_ref_us``: pymavlink's own HIL_SENSOR pack time on this machine, the yardstick
    the README's absolute figures are quoted against."""
    out: dict[str, float] = {}
    ref = figures.get("codec_pack_hil_sensor_pymavlink_us")
    if ref is not None:
        out["machine_ref_us"] = float(ref)
    both = {**figures, **out}
    for key, num, den, _, _ in RATIOS:
        if num in both and den in both and both[den] > 0:
            out[key] = float(both[num]) / float(both[den])
    return out


def _goal_met(value: float, goal: str) -> str:
    if not goal:
        return ""
    op, limit = goal.split()
    ok = {">=": value >= float(limit), "<=": value <= float(limit),
          "<": value < float(limit)}[op]
    return f"goal {goal}: {'met' if ok else 'NOT met'}"


def run(selected: list[str] | None = None, as_json: bool = False) -> int:
    figures: dict[str, float | int] = {}
    for name, target in BENCHMARKS:
        if selected and name not in selected:
            continue
        mod_name, func_name = target.split(":")
        func: Callable[[], dict[str, float | int]] = getattr(
            importlib.import_module(mod_name), func_name
        )
        if not as_json:
            print(f"[{name}] running ...", file=sys.stderr, flush=True)
        result = func()
        figures.update(result)
        if not as_json:
            for key, value in result.items():
                text = f"{value:.4g}" if isinstance(value, float) else str(value)
                print(f"{key:40s} {text}")
    extra = derived(figures)
    figures.update(extra)
    if "machine_ref_us" in figures:
        # measured again at the end: a run whose machine changed speed in between (a
        # neighbour's load, frequency scaling) says so, instead of passing for a quiet one
        from hitl_bridge.bench.codec import machine_reference_us

        end = machine_reference_us()
        figures["machine_ref_us_end"] = end
        figures["machine_ref_drift"] = end / float(figures["machine_ref_us"])
    if as_json:
        print(json.dumps(figures, sort_keys=True))
        return 0
    if "machine_ref_us" in figures:
        print(f"\n[ratios] machine reference: pymavlink packs a HIL_SENSOR in "
              f"{figures['machine_ref_us']:.3g} us here ({figures['machine_ref_us_end']:.3g} "
              "us at the end)")
        drift = float(figures["machine_ref_drift"])
        if not DRIFT_OK[0] <= drift <= DRIFT_OK[1]:
            print(f"WARNING: the machine reference moved by a factor {drift:.2f} during the "
                  "run: the machine's load or speed changed, so this run's figures are not "
                  "comparable with a quiet run's; rerun before quoting them")
    rows = [(k, g, w) for k, _, _, g, w in RATIOS] + OWN_RATIOS
    for key, goal, what in rows:
        if key in figures:
            value = float(figures[key])
            print(f"{key:40s} {value:<8.3g} {_goal_met(value, goal):22s} {what}")
    return 0
