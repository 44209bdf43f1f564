"""hitl_bridge.bridge.px4_launch and the sitl speed rule without PX4: what ``--px4`` accepts,
the environment PX4 gets, and stopping a child (a fake launcher) cleanly or by the grace."""

from __future__ import annotations

import json
import lzma
import os
import sys
import time
from pathlib import Path

import pytest

from hitl_bridge.bridge.px4_launch import (
    MAX_SPEED_NOMINAL,
    Px4LaunchError,
    Px4Process,
    check_param_names,
    find_px4,
    param_env,
    speed_env,
)
from hitl_bridge.bridge.px4_params import Px4Param
from hitl_bridge.experiments.commands import UsageError, sitl_speed
from hitl_bridge.mavlink.param_store import ParamType


def test_speed_is_real_time_by_default_max_or_a_factor() -> None:
    assert sitl_speed(None, {}) == 1.0  # as PX4's other simulators
    assert sitl_speed("max", {}) is None and sitl_speed("MAX", {}) is None
    assert sitl_speed("2.5", {}) == 2.5
    assert sitl_speed(None, {"PX4_SIM_SPEED_FACTOR": "4"}) == 4.0
    assert sitl_speed("1", {"PX4_SIM_SPEED_FACTOR": "4"}) == 1.0  # --speed wins
    for bad in ("0", "-1", "inf", "nan", "fast"):
        with pytest.raises(UsageError, match="--speed"):
            sitl_speed(bad, {})
    with pytest.raises(UsageError, match="PX4_SIM_SPEED_FACTOR"):
        sitl_speed(None, {"PX4_SIM_SPEED_FACTOR": "x"})


def test_px4_gets_the_speed_it_is_paced_at() -> None:
    assert speed_env(3.0, {}) == "3"
    assert speed_env(None, {}) == f"{MAX_SPEED_NOMINAL:g}"
    assert speed_env(None, {"PX4_SIM_SPEED_FACTOR": "20"}) == "20"


def test_param_env_formats_values_as_px4_param_set_parses_them() -> None:
    env = param_env([Px4Param("PWM_MAIN_FUNC1", 101, ParamType.INT32),
                     Px4Param("VT_ARSP_TRANS", 18.0, ParamType.REAL32),
                     Px4Param("CA_ROTOR0_KM", -0.028, ParamType.REAL32)])
    assert env == {"PX4_PARAM_PWM_MAIN_FUNC1": "101", "PX4_PARAM_VT_ARSP_TRANS": "18.0",
                   "PX4_PARAM_CA_ROTOR0_KM": "-0.028"}


def _exe(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    path.chmod(0o755)
    return path


def test_find_px4_accepts_a_build_its_binary_or_a_launcher(tmp_path: Path) -> None:
    build = tmp_path / "build"
    _exe(build / "bin" / "px4", "#!/bin/sh\n")
    (build / "etc" / "init.d-posix").mkdir(parents=True)
    (build / "etc" / "init.d-posix" / "rcS").write_text("")
    got = find_px4(build)
    assert got.px4_bin == (build / "bin" / "px4").resolve() and got.launcher is None
    launcher = _exe(tmp_path / "run-px4-sitl", "#!/bin/bash\nexec px4 \"$@\"\n")
    assert find_px4(launcher).launcher == launcher.resolve()
    cases = {tmp_path / "missing": "no such file", tmp_path: "not a PX4 SITL build",
             Path(sys.executable).resolve(): "not PX4",
             _exe(tmp_path / "other.sh", "#!/bin/sh\necho hi\n"): "not PX4"}
    noexec = tmp_path / "plain"
    noexec.write_text("px4")
    cases[noexec] = "not executable"
    for path, msg in cases.items():
        with pytest.raises(Px4LaunchError, match=msg) as exc:
            find_px4(path)
        assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_unknown_names_are_refused_before_px4_starts(tmp_path: Path) -> None:
    launcher = _exe(tmp_path / "run-px4-sitl", "#!/bin/sh\npx4\n")
    (tmp_path / "etc" / "extras").mkdir(parents=True)
    with lzma.open(tmp_path / "etc" / "extras" / "parameters.json.xz", "wt") as f:
        json.dump({"parameters": [{"name": "VT_TYPE"}, {"name": "MPC_THR_HOVER"}]}, f)
    build = find_px4(launcher)
    ok = [Px4Param("VT_TYPE", 2, ParamType.INT32)]
    check_param_names(build, ok, "a.params")
    with pytest.raises(Px4LaunchError, match="a.params: .* has no parameter NO_SUCH"):
        check_param_names(build, ok + [Px4Param("NO_SUCH", 1, ParamType.INT32)], "a.params")


FAKE = """#!/bin/sh
# a stand-in for run-px4-sitl: prints like px4, has a child, reacts to SIGTERM or not
echo "INFO  [px4] instance: $1"
echo "ERROR [param] Parameter NO_SUCH not found."
echo "ERROR [param] Parameter UXRCE_DDS_KEY not found."
echo "workdir=$PX4_SITL_WORKDIR keep=$PX4_SITL_KEEP speed=$PX4_SIM_SPEED_FACTOR"
{on_term}
sleep 1000 &
echo "ready"
while :; do sleep 0.05; done
"""


def _pids_with(marker: str) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                environ = (d / "environ").read_bytes()
            except OSError:
                continue
            if marker.encode() in environ:
                out.append(int(d.name))
    return out


def _wait_for_line(p: Px4Process, text: str) -> None:
    deadline = time.monotonic() + 20
    while not any(text in ln for ln in p.log_lines()):
        assert time.monotonic() < deadline, p.log_lines()
        time.sleep(0.02)


@pytest.mark.parametrize("obeys_sigterm", [True, False])
def test_a_px4_child_stops_on_sigterm_or_is_killed_after_the_grace(
        tmp_path: Path, obeys_sigterm: bool) -> None:
    on_term = ("trap 'echo PX4 Exiting...; kill $!; exit 0' TERM" if obeys_sigterm
               else "trap '' TERM")
    launcher = _exe(tmp_path / "fake-px4-sitl", FAKE.replace("{on_term}", on_term))
    marker = f"HITL_TEST_MARKER={tmp_path.name}"
    p = Px4Process(find_px4(launcher), 3, env={"PX4_SIM_SPEED_FACTOR": "5",
                                               "HITL_TEST_MARKER": tmp_path.name},
                   log_path=tmp_path / "px4.log", workdir=tmp_path / "wd", grace_s=1.0)
    p.start()
    _wait_for_line(p, "ready")
    assert p.unknown_params(["NO_SUCH", "VT_TYPE"]) == ["NO_SUCH"]
    assert any(f"workdir={tmp_path / 'wd'} keep=1 speed=5" in ln for ln in p.log_lines())
    assert p.last_line() == "ready"
    assert len(_pids_with(marker)) >= 2  # the launcher and its child
    t0 = time.monotonic()
    p.request_stop()
    while p.poll() is None:
        assert time.monotonic() - t0 < 20
        time.sleep(0.02)
    assert p.killed is (not obeys_sigterm)
    if obeys_sigterm:
        assert p.proc is not None and p.proc.returncode == 0
    else:
        assert time.monotonic() - t0 >= 1.0  # the grace, then SIGKILL of the group
    deadline = time.monotonic() + 10
    while _pids_with(marker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _pids_with(marker), "a process of the group survived"
    assert os.path.isdir(tmp_path / "wd")
