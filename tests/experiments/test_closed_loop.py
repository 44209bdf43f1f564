"""The flight-control stack on the plant, called directly (no MAVLink): the paper's 3 deg steps
in RW hover and FW cruise, clean and disturbed, for the three controllers; the fair tuning of the
baselines; the full mission from take-off to landing."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

from hitl_bridge.autopilot.autopilot import MissionCommander
from hitl_bridge.autopilot.commander.mission import MissionPhase
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.experiments import metrics as m
from hitl_bridge.experiments import tune
from hitl_bridge.experiments.columns import COL
from hitl_bridge.experiments.runner import RunLog, build, run_direct
from hitl_bridge.experiments.scenario import load_scenario
from hitl_bridge.experiments.variants import DEFAULT_TUNE_FILE, apply_variant, load_choice

Definition = Literal["step", "shaped"]
Model = Literal["paper", "extended"]
CONTROLLERS = ("fxtdo-fxtismc", "ndi", "ftdo-ntsmc")
STEPS = ("step_rw_clean", "step_fw_clean", "step_rw_disturbed", "step_fw_disturbed")
DT = 0.004
AXES = ("roll", "pitch", "yaw")
#: the reference definition and vehicle model a run flies: the scenarios' own (the paper's
#: raw step on the paper's model), and the shaped reference on the extended model that the
#: shipped controller files were tuned in (issue 11)
VARIANTS: dict[str, tuple[Definition | None, Model | None]] = {
    "paper": (None, None), "shaped-extended": ("shaped", "extended"),
    "shaped-paper": ("shaped", "paper")}
_cache: dict[tuple[str, str, str, str | None], RunLog] = {}


def fly(scenario: str, controller: str, variant: str = "shaped-extended",
        controller_file: str | None = None) -> RunLog:
    """One step run, cached; ``controller_file`` replaces the controller's shipped file."""
    key = (scenario, controller, variant, controller_file)
    if key not in _cache:
        sc = load_scenario(f"configs/scenarios/{scenario}.yaml",
                           controller=controller_file or controller)
        _cache[key] = run_direct(build(apply_variant(sc, *VARIANTS[variant])))
    return _cache[key]


def errors_deg(log: RunLog) -> dict[str, np.ndarray]:
    return {ax: log.column(f"{ax}_deg") - log.column(f"{ax}_ref_deg") for ax in AXES}


def mean_settling_s(log: RunLog) -> float:
    t = log.column("t_s")
    out = []
    for ax in AXES:
        ref = log.column(f"{ax}_ref_deg")
        out.append(m.settling_time_s(t, log.column(f"{ax}_deg"), ref[0], ref[-1], 2.0))
    return float(np.mean(out))


@pytest.mark.parametrize("variant", ["paper", "shaped-extended"])
@pytest.mark.parametrize("scenario", STEPS)
def test_steps_fly_without_nan_or_chattering(scenario: str, variant: str) -> None:
    rmse = {}
    for c in CONTROLLERS:
        log = fly(scenario, c, variant)
        d = log.data[: log.n]
        assert log.n == 2500 and np.all(np.isfinite(d[:, COL["roll_deg"]:COL["q_bar_pa"] + 1]))
        e = errors_deg(log)
        rmse[c] = [m.rmse(e[ax]) for ax in AXES]
        # chattering index: total variation of the commands over the last 5 s, per second.
        # Throttles are 0..1, surfaces in degrees. A 20 Hz limit cycle of +-1 % throttle would
        # be 0.8 /s, of +-1 deg on a surface 80 deg/s; the bounds sit well below both.
        tail = d[d[:, 0] >= 5.0]
        tv = np.abs(np.diff(tail[:, COL["throttle_1"]:COL["ruddervator_left_deg"] + 1],
                            axis=0)).sum(axis=0) / 5.0
        if c != "ftdo-ntsmc":  # the sign-based Levant observer chatters by design
            assert tv[:4].max() < 0.2, (c, tv)
            assert tv[5:].max() < 40.0, (c, tv)
    print(f"\n{scenario} ({variant}): attitude RMSE (deg) roll/pitch/yaw: " + "; ".join(
        f"{c} {np.round(v, 3).tolist()}" for c, v in rmse.items()))
    # the paper's controller keeps every axis within a fraction of a degree of the raw step
    # reference (RMSE includes the 0.32 s the reference differentiator's profile needs to
    # cover the 3 deg, which the attitude follows with either definition)
    assert max(rmse["fxtdo-fxtismc"]) < 0.6


def test_fxtismc_settles_the_clean_steps_without_overshoot() -> None:
    # the shaped reference: e1 against the differentiator's profile, which the attitude follows
    for scenario, axes in (("step_rw_clean", AXES), ("step_fw_clean", ("roll", "pitch"))):
        log = fly(scenario, "fxtdo-fxtismc")
        t = log.column("t_s")
        for ax in axes:
            y, ref = log.column(f"{ax}_deg"), log.column(f"{ax}_ref_deg")
            # the TD's profile takes 0.32 s; 2 % band; overshoot under the paper's 1.03 % (RW)
            # and 4.18 % (FW)
            assert m.settling_time_s(t, y, ref[0], ref[-1], 2.0) < 1.5, (scenario, ax)
            assert m.overshoot_pct(t, y, ref[0], ref[-1], 2.0) < 2.0, (scenario, ax)


def test_fxtismc_on_the_raw_step_settles_within_the_slow_pole_bound() -> None:
    # the paper's definition: once the differentiator's profile has reached the step (0.32 s
    # for 3 deg at r = 2 rad/s^2), e1 is on the Table 1 surface, whose slow pole is -1.15 rad/s
    # or faster (tests/autopilot/test_reference_definition.py); even a full 3 deg error left
    # then reaches the 2 % band within 0.32 + ln(50) / 1.15 = 3.72 s. The transient lands
    # closer: the clean steps settle in 0.3-1.9 s on every axis but the FW yaw (a coordinated
    # turn's, not a step)
    bound_s = 0.32 + math.log(50) / 1.15
    for scenario, axes in (("step_rw_clean", AXES), ("step_fw_clean", ("roll", "pitch"))):
        log = fly(scenario, "fxtdo-fxtismc", "paper")
        t = log.column("t_s")
        for ax in axes:
            y, ref = log.column(f"{ax}_deg"), log.column(f"{ax}_ref_deg")
            assert m.settling_time_s(t, y, ref[0], ref[-1], 2.0) < bound_s, (scenario, ax)


def test_baselines_are_tuned_to_the_same_rw_step_settling_time() -> None:
    # configs/controllers/*.yaml: the smallest gain whose mean 2 % settling time in the clean
    # RW step is no longer than FxTDO-FxTISMC's. Grid steps of ~10 % in gain move the mean by
    # ~10-15 %, so the baselines sit within 20 % below it.
    ref = mean_settling_s(fly("step_rw_clean", "fxtdo-fxtismc"))
    for c in ("ndi", "ftdo-ntsmc"):
        ts = mean_settling_s(fly("step_rw_clean", c))
        print(f"mean settling: fxtdo-fxtismc {ref:.3f} s, {c} {ts:.3f} s")
        assert 0.8 * ref <= ts <= ref


@pytest.mark.parametrize("definition", ["step", "shaped"])
def test_tune_file_fair_gains_meet_criterion_c(definition: Definition, tmp_path: Path) -> None:
    # docs/tune.json, what reproduce flies by default: each baseline's fair gain, flown here
    # on the paper's model, settles the clean RW step no slower than FxTDO-FxTISMC with
    # Table 1's gains (criterion C(1), docs/tuning.md). Unless it is the grid's smallest, the
    # grid's previous gain g' was too slow; settling time goes roughly as 1 / gain, so the
    # fair gain g settles no faster than (g' / g) of FxTDO-FxTISMC's, less 10 % for the
    # saturation and the fractional powers that bend the 1 / gain rule
    variant = "paper" if definition == "step" else "shaped-paper"
    ref = mean_settling_s(fly("step_rw_clean", "fxtdo-fxtismc", variant))
    for c in ("ndi", "ftdo-ntsmc"):
        path = load_choice(DEFAULT_TUNE_FILE, definition, c, "fair", tmp_path)
        ts = mean_settling_s(fly("step_rw_clean", c, variant, str(path)))
        name, grid = next(iter(tune.GRIDS[c].items()))
        point = json.loads(DEFAULT_TUNE_FILE.read_text())["definitions"][definition][
            "controllers"][c]["fair"]["point"]
        k = grid.index(point[name])
        print(f"{definition}: mean settling fxtdo-fxtismc {ref:.3f} s, {c} ({name} "
              f"{point[name]}) {ts:.3f} s")
        assert ts <= ref
        if k > 0:
            assert ts >= 0.9 * grid[k - 1] / grid[k] * ref


def test_full_mission_flies_from_takeoff_to_landing() -> None:
    sc = load_scenario("configs/scenarios/full_mission.yaml")
    run = build(sc)
    log = run_direct(run)
    t, h = log.column("t_s"), log.column("altitude_m")
    state = log.column("vtol_state")
    fwd = m.transitions(t, state, int(VtolState.TRANSITION_FW), h)
    back = m.transitions(t, state, int(VtolState.TRANSITION_MC), h)
    print(f"\nforward transition {fwd[0]['duration_s']:.3f} s (paper 3.456 s), altitude change "
          f"{fwd[0]['altitude_change_m']:.2f} m; backward {back[0]['duration_s']:.3f} s (paper "
          f"35.044 s), altitude change {back[0]['altitude_change_m']:.2f} m (paper < 1 m)")
    assert len(fwd) == 1 and len(back) == 1 and fwd[0]["completed"] and back[0]["completed"]
    # forward: the pusher's 80 N accelerates 11 kg at ~6.5 m/s^2 net of drag to 18 m/s
    assert 2.0 < fwd[0]["duration_s"] < 5.0
    # backward: drag alone (pusher off, pitch <= 2 deg) bleeds 21 -> 8 m/s
    assert 15.0 < back[0]["duration_s"] < 50.0
    assert fwd[0]["altitude_change_m"] < 1.0 and back[0]["altitude_change_m"] < 2.0
    # cruise at 150 m and 21 m/s
    fw = state == int(VtolState.FW)
    cruise = fw & (t > fwd[0]["start_s"] + 15.0)
    assert np.all(np.abs(h[cruise] - 150.0) < 2.0)
    assert abs(float(np.mean(log.column("airspeed_m_s")[cruise])) - 21.0) < 0.5
    # the roll program is followed within a degree
    roll_err = log.column("roll_deg")[cruise] - log.column("roll_ref_deg")[cruise]
    assert np.abs(roll_err).max() < 1.0
    # landed, disarmed, on the ground, upright
    assert isinstance(run.commander, MissionCommander)
    mission = run.commander.mission
    assert mission.phase == MissionPhase.DONE
    assert run.plant.truth().on_ground and not run.autopilot.armed
    assert np.all(np.abs(np.degrees(run.plant.euler_rad()[:2])) < 3.0)
    assert run.autopilot.invalid_steps == 0
    assert math.isfinite(float(log.column("q_bar_pa").max()))
