"""Bad input from the user gets one clear line and costs nothing (issue 14, item 2): config
files that are hostile (an alias bomb), broken (not UTF-8, 20,000 levels deep, a 400-digit
number, ``kind:`` a list) or too big; PX4 ``.params`` files of binary junk; command-line values
that are NaN, infinite, negative or too big. Each CLI case runs as a real process: exit code
2, exactly one ``error:`` line naming the file and the key (or the flag), no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hitl_bridge.bridge import px4_params
from hitl_bridge.core import config
from hitl_bridge.core.config import ConfigError

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
VEHICLE = ROOT / "configs/vehicles/dual_system_hybrid.yaml"
SCENARIO = ROOT / "configs/scenarios/step_rw_clean.yaml"


def _cli(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", "hitl_bridge", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _main(argv: list[str], capsys: pytest.CaptureFixture[str]
          ) -> subprocess.CompletedProcess[str]:
    """``main(argv)`` in this process, from the repository root, as a CompletedProcess
    (argparse exits by SystemExit)."""
    from hitl_bridge.cli import main

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(cwd)
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(argv, rc, out, err)


def _one_error_line(p: subprocess.CompletedProcess[str]) -> str:
    """Exit code 2, one ``error:`` line, no traceback; returns that line."""
    assert "Traceback" not in p.stderr, p.stderr[-3000:]
    assert p.returncode == 2, (p.returncode, p.stderr[-3000:])
    errors = [ln for ln in p.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1, p.stderr[-3000:]
    assert len(errors[0]) < 400, errors[0][:400]
    return errors[0]


# ------------------------------------------------------------------------------ configs

def _alias_bomb_value() -> bytes:
    """~300 bytes: nine aliases of nine aliases ... 9**8 = 43 million values once expanded
    (what a loader that expands aliases, or an error message that prints the value, pays)."""
    text = "[&a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"
    prev = "a"
    for name in "bcdefgh":
        text += f", &{name} [" + ", ".join([f"*{prev}"] * 9) + "]"
        prev = name
    return (text + "]").encode()


def _vehicle_with(mass_text: bytes) -> bytes:
    raw = VEHICLE.read_bytes()
    start = raw.index(b"\nmass_kg:") + 1
    end = raw.index(b"\n", start)
    return raw[:start] + b"mass_kg: " + mass_text + raw[end:]


#: name -> (file bytes, the key path the error must name, words the error must contain)
BAD_FILES: dict[str, tuple[bytes, str, str]] = {
    # the vehicle file with the bomb as mass_kg: before, 158 s and 3 GB to print the error
    "alias_bomb": (_vehicle_with(_alias_bomb_value()), "mass_kg", "aliases expanded"),
    "not_utf8": (_vehicle_with(b"\xff\xfe 11"), "mass_kg", "UTF-8"),
    "kind_list": (b"kind: [vehicle, sim]\n", "kind", "one of"),
    "kind_mapping": (b"kind: {vehicle: 1}\n", "kind", "one of"),
    "400_digits": (_vehicle_with(b"9" * 400), "mass_kg", "a finite number"),
    "deep_20000": (_vehicle_with(b"[" * 20000 + b"]" * 20000), "mass_kg", "levels"),
    "recursive_alias": (_vehicle_with(b"&r [1, *r]"), "mass_kg", "recursive alias"),
    "huge_scalar": (_vehicle_with(b"9" * 5000), "mass_kg", "characters"),
}


@pytest.fixture(params=sorted(BAD_FILES))
def bad_file(request: pytest.FixtureRequest, tmp_path: Path) -> tuple[Path, str, str]:
    content, key, words = BAD_FILES[request.param]
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    return path, key, words


def test_loader_names_file_and_key_in_one_line(bad_file: tuple[Path, str, str]) -> None:
    path, key, words = bad_file
    t0 = time.perf_counter()
    with pytest.raises(ConfigError) as err:
        config.load(path)
    # the generous bound is for a loaded CI machine; the refusal itself is by count, below
    assert time.perf_counter() - t0 < 20.0
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 300, msg
    assert msg.startswith(f"{path}: {key}"), msg
    assert words in msg


def test_alias_bomb_is_refused_by_count_before_it_is_expanded(tmp_path: Path) -> None:
    """The loader counts values through aliases while composing (no Python object of the bomb
    is ever built) and refuses at MAX_VALUES; the error names the first item over the limit."""
    path = tmp_path / "bomb.yaml"
    path.write_bytes(b"kind: vehicle\nmass_kg: " + _alias_bomb_value() + b"\n")
    assert path.stat().st_size < 410
    with pytest.raises(ConfigError) as err:
        config.read_yaml(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: mass_kg[5]: expected at most {config.MAX_VALUES} values")
    # 9**6 + ... : the count of the part composed so far, not of the whole bomb (9**8)
    expanded = int(msg.rsplit("expands to ", 1)[1].rstrip(")"))
    assert config.MAX_VALUES < expanded < 9 * config.MAX_VALUES


def test_an_alias_within_the_limits_still_works(tmp_path: Path) -> None:
    """Anchors and aliases are legitimate YAML: a file that reuses a block loads."""
    text = VEHICLE.read_text()
    path = tmp_path / "anchored.yaml"
    path.write_text("defaults: &mass 11.0\n" + text.replace("mass_kg: 11.0", "mass_kg: *mass"))
    _, data = config.read_yaml(path)
    assert data["mass_kg"] == 11.0


def test_a_file_over_the_size_limit_is_refused_unread(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_bytes(VEHICLE.read_bytes() + b"#" * config.MAX_FILE_BYTES)
    with pytest.raises(ConfigError, match="at most 1048576 bytes"):
        config.load(path)


def test_error_values_are_quoted_short_whatever_their_size() -> None:
    nested: list[object] = ["x"] * 9
    for _ in range(7):  # the alias bomb as Python objects: shared, 9**8 leaves
        nested = [nested] * 9
    t0 = time.perf_counter()
    text = config.short(nested)
    assert time.perf_counter() - t0 < 1.0
    assert len(text) <= 80
    assert len(config.short("y" * 10**6)) <= 80
    assert len(config.short(10**4000)) <= 80  # repr() itself refuses ints over 4300 digits


CONFIG_COMMANDS = {"check-config": ["check-config"], "fly": ["fly"],
                   "sitl--vehicle": ["sitl", "--listen", "tcpin://127.0.0.1:0", "--vehicle"]}


def _bad_config_file(tmp_path: Path, command: str, case: str) -> tuple[Path, str]:
    content, _, words = BAD_FILES[case]
    if command == "fly" and case == "400_digits":  # in a scenario's number
        content = SCENARIO.read_bytes().replace(b"duration_s: 10.0", b"duration_s: " + b"9" * 400)
    elif command == "fly":  # fly wants a scenario: the same mistakes in a scenario file
        content = content.replace(b"kind: vehicle", b"kind: scenario")
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    return path, words


@pytest.mark.parametrize("command", sorted(CONFIG_COMMANDS))
@pytest.mark.parametrize("case", ["alias_bomb", "not_utf8", "kind_list", "deep_20000",
                                  "400_digits"])
def test_cli_bad_config_is_one_line_exit_2(tmp_path: Path, command: str, case: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path, words = _bad_config_file(tmp_path, command, case)
    line = _one_error_line(_main([*CONFIG_COMMANDS[command], str(path)], capsys))
    assert line.startswith(f"error: {path}: ") and words in line, line


@pytest.mark.parametrize("command", sorted(CONFIG_COMMANDS))
def test_alias_bomb_through_a_real_process_fails_fast(tmp_path: Path, command: str) -> None:
    path, words = _bad_config_file(tmp_path, command, "alias_bomb")
    t0 = time.monotonic()
    line = _one_error_line(_cli(*CONFIG_COMMANDS[command], str(path)))
    assert time.monotonic() - t0 < 60.0  # start-up included; before the fix: 158 s, 3 GB
    assert line.startswith(f"error: {path}: mass_kg") and words in line, line


# ------------------------------------------------------------------------- .params files

PARAM_JUNK: dict[str, bytes] = {
    "binary": bytes(range(256)) * 4,
    "huge_line": b"1\t1\tMC_ROLL_P\t" + b"1" * 10_000_000 + b"\t9\n",
    "not_utf8": b"1\t1\tMC_ROLL_\xff\t6.5\t9\n",
    "long_value": b"1\t1\tMC_ROLL_P\t" + b"9" * 200 + b"\t6\n",
}


@pytest.mark.parametrize("case", sorted(PARAM_JUNK))
def test_params_file_junk_is_one_line(tmp_path: Path, case: str) -> None:
    path = tmp_path / "junk.params"
    path.write_bytes(PARAM_JUNK[case])
    with pytest.raises(px4_params.ParamFileError) as err:
        px4_params.read_param_file(path)
    msg = str(err.value)
    assert "\n" not in msg and len(msg) < 200, msg[:300]
    assert msg.startswith(f"{path}"), msg


PARAM_COMMANDS = {"px4-params": ["px4-params"],
                  "sitl": ["sitl", "--listen", "tcpin://127.0.0.1:0", "--px4-params"]}


@pytest.mark.parametrize("case", ["binary", "not_utf8", "huge_line"])
@pytest.mark.parametrize("command", sorted(PARAM_COMMANDS))
def test_cli_params_junk_is_one_line_exit_2(tmp_path: Path, case: str, command: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "junk.params"
    path.write_bytes(PARAM_JUNK[case])
    line = _one_error_line(_main([*PARAM_COMMANDS[command], str(path)], capsys))
    assert str(path) in line


@pytest.mark.parametrize("command", sorted(PARAM_COMMANDS))
def test_params_junk_through_a_real_process(tmp_path: Path, command: str) -> None:
    path = tmp_path / "junk.params"
    path.write_bytes(PARAM_JUNK["not_utf8"])
    line = _one_error_line(_cli(*PARAM_COMMANDS[command], str(path)))
    assert line.startswith(f"error: {path}:1: expected UTF-8 text"), line


def test_unreadable_params_file_is_one_line(tmp_path: Path) -> None:
    if os.geteuid() == 0:
        pytest.skip("root reads every file")
    path = tmp_path / "locked.params"
    path.write_text("1\t1\tMC_ROLL_P\t6.5\t9\n")
    path.chmod(0)
    _one_error_line(_cli("px4-params", str(path)))


# ---------------------------------------------------------------------- command-line values

STEP = "configs/scenarios/step_rw_clean.yaml"
BAD_ARGS: list[tuple[list[str], str]] = [
    # (argv, what the one error line must contain)
    (["fly", STEP, "--duration", "nan"], "--duration: expected a number > 0, got 'nan'"),
    (["fly", STEP, "--duration", "-1"], "--duration: expected a number > 0"),
    (["fly", STEP, "--duration", "0"], "--duration: expected a number > 0"),
    (["fly", STEP, "--duration", "inf"], "--duration: expected a number > 0"),
    (["fly", STEP, "--seed", "-1"], "--seed: expected an integer >= 0"),
    (["fly", STEP, "--seed", "9" * 30], "--seed: expected an integer >= 0 and <= "
                                        "9223372036854775807"),
    (["fly", STEP, "--seed", "9" * 5000], "--seed: expected an integer"),
    (["autopilot", "--hover", "nan"], "--hover: expected a number >= 0 and <= 5000"),
    (["autopilot", "--hover", "-3"], "--hover: expected a number >= 0"),
    (["sitl", "--speed", "nan"], "--speed must be a real-time factor > 0 or 'max'"),
    (["sitl", "--speed", "inf"], "--speed must be a real-time factor > 0 or 'max'"),
    (["sitl", "--timeout", "-1"], "--timeout: expected a number > 0"),
    (["sitl", "--prelock-speed", "nan"], "--prelock-speed: expected a number >= 0"),
    (["sitl", "--prelock-speed", "-1"], "--prelock-speed: expected a number >= 0"),
    (["sitl", "--duration", "inf"], "--duration: expected a number > 0"),
    (["sitl", "--seed", "-5"], "--seed: expected an integer >= 0"),
    (["hitl", "--baud", "-1"], "--baud: expected an integer >= 1"),
    (["hitl", "--baud", "nan"], "--baud: expected an integer >= 1"),
    (["hitl", "--baud", "9" * 20], "--baud: expected an integer >= 1 and <= 2147483647"),
    (["hitl", "--duration", "nan"], "--duration: expected a number > 0"),
    (["px4-params", "--timeout", "inf", "configs/px4/dual_system_hybrid.params"],
     "--timeout: expected a number > 0"),
    (["campaign", STEP, "--seeds", "-1"], "--seeds: expected an integer >= 1"),
    (["campaign", STEP, "--seeds", "inf"], "--seeds: expected an integer >= 1"),
    (["campaign", STEP, "--jobs", "0"], "--jobs: expected an integer >= 1"),
    (["campaign", STEP, "--first-seed", str(2**63 - 10), "--seeds", "20"],
     "expected seeds of 64 bits"),
    (["reproduce", "--only", "nan"], "--only: invalid int value: 'nan'"),
    (["reproduce", "--only", "-2"], "--only: invalid choice"),
    (["reproduce", "--jobs", "-1"], "--jobs: expected an integer >= 1"),
    (["fly", "--no-such-flag"], "unrecognized arguments: --no-such-flag"),
]


@pytest.mark.parametrize("argv,says", BAD_ARGS, ids=[" ".join(a[0])[:60] for a in BAD_ARGS])
def test_bad_cli_value_is_one_line_exit_2(argv: list[str], says: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    """Every case through the CLI's main() (fast); one per command below as a real process."""
    assert says in _one_error_line(_main(argv, capsys))


#: one case per command (and per kind of check) as a real process: exit code and stderr
SUBPROCESS_CASES = [0, 7, 9, 12, 16, 20, 21, 25]


@pytest.mark.parametrize("case", SUBPROCESS_CASES,
                         ids=[" ".join(BAD_ARGS[i][0])[:60] for i in SUBPROCESS_CASES])
def test_bad_cli_value_in_a_real_process(case: int) -> None:
    argv, says = BAD_ARGS[case]
    assert says in _one_error_line(_cli(*argv))


def test_fly_duration_beyond_memory_states_the_arithmetic() -> None:
    """--duration 1e9 was a MemoryError from allocating the log: 1e9 s x 250 Hz x 58 columns
    x 8 B = 116 TB. The limit is that arithmetic against the memory available, not a
    constant."""
    line = _one_error_line(_cli("fly", STEP, "--duration", "1e9"))
    assert line.startswith(f"error: {STEP}: --duration: expected at most "), line
    assert "250 Hz x 58 columns x 8 B = 116 kB per simulated second, 116 TB for this run" \
        in line


def test_duration_in_a_scenario_file_has_the_same_memory_rule(tmp_path: Path) -> None:
    path = tmp_path / "long.yaml"
    path.write_text((ROOT / STEP).read_text().replace("duration_s: 10.0", "duration_s: 1e12"))
    with pytest.raises(ConfigError, match=r": duration_s: expected at most \d+ s: the run's "
                       "log is held in memory"):
        from hitl_bridge.experiments.scenario import load_scenario

        load_scenario(path)


def test_fly_out_naming_a_file_is_one_line_before_flying(tmp_path: Path) -> None:
    target = tmp_path / "a_file"
    target.write_text("keep me")
    line = _one_error_line(_cli("fly", STEP, "--out", str(target), "--no-figures"))
    assert line == f"error: --out {target}: expected a directory, got an existing file"
    assert target.read_text() == "keep me"


def test_fly_out_in_an_unwritable_place_is_one_line() -> None:
    # /proc refuses a new directory even to root
    line = _one_error_line(_cli("fly", STEP, "--out", "/proc/hitl-bridge-test/run"))
    assert line.startswith("error: --out /proc/hitl-bridge-test/run: expected a directory that "
                           "can be created")


@pytest.mark.parametrize("argv", [
    ["sitl", "--summary-json", "/proc/hitl-bridge-test/s.json"],
    ["sitl", "--tlog", "/tmp"],
    ["autopilot", "--scenario", STEP, "--log", "/proc/hitl-bridge-test/a.csv"],
    ["campaign", STEP, "--out", "/proc/hitl-bridge-test"],
], ids=["summary-json", "tlog-dir", "autopilot-log", "campaign-out"])
def test_output_paths_are_checked_before_the_run(argv: list[str]) -> None:
    _one_error_line(_cli(*argv))


@pytest.mark.serial
def test_hitl_without_duration_starts_and_stops_on_sigterm(tmp_path: Path) -> None:
    """``hitl --device DEV --baud B``, the documented command, with no --duration: it used to
    die at start-up allocating a jitter record for 1e9 s (1.82 TiB); now it runs until
    SIGTERM and prints its summary."""
    import select
    import signal

    master, slave = os.openpty()
    summary = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [PY, "-m", "hitl_bridge", "hitl", "--device", os.ttyname(slave), "--baud", "921600",
         "--gcs", "udpout://127.0.0.1:9", "--summary-json", str(summary)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the loop is running once HIL frames come out of the pty (an event, not a sleep)
        # (600 s: a cold numba cache compiles the plant first, minutes on a loaded machine)
        received = 0
        deadline = time.monotonic() + 600
        while received < 10_000 and time.monotonic() < deadline and proc.poll() is None:
            if select.select([master], [], [], 0.1)[0]:
                received += len(os.read(master, 1 << 16))
        if proc.poll() is not None or received < 10_000:
            proc.kill()  # never wait on a process that may still be running
            _, err = proc.communicate(timeout=30)
            raise AssertionError(f"hitl sent {received} bytes: {err[-2000:]}")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        os.close(master)
        os.close(slave)
    assert proc.returncode == 0, err[-2000:]
    assert "Traceback" not in err
    assert out.splitlines()[0].startswith("hitl: serial://")
    assert out.splitlines()[-1].startswith("hitl: sim "), out
    assert summary.is_file()


def test_output_dir_probe_leaves_no_trace(tmp_path: Path) -> None:
    from hitl_bridge.core.cli_args import output_dir

    out = tmp_path / "a" / "b" / "c"
    output_dir(out, "--out", keep=False)
    assert not (tmp_path / "a").exists()
    output_dir(out, "--out")
    assert out.is_dir()


def test_signing_key_from_a_device_is_refused_without_reading_it_whole() -> None:
    """``autopilot --signing-key /dev/zero`` read forever (Path.read_bytes of a device)."""
    from hitl_bridge.standin.gcs import load_signing_key

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="more than 1024 bytes"):
        load_signing_key("/dev/zero")
    assert time.perf_counter() - t0 < 5.0
