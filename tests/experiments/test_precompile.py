"""The cold-cache compile on both cores (hitl_bridge.experiments.precompile, issue 13 item 3):
when it starts a second process, and that process's own run."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hitl_bridge.experiments import precompile


def test_a_cache_without_a_compiled_plant_is_cold(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert precompile.cache_is_cold()
    other = tmp_path / "estimation_0123" / "kernels.estimator_step-532.py311.nbi"
    other.parent.mkdir()
    other.write_bytes(b"")
    assert precompile.cache_is_cold()  # the autopilot's kernels alone: the plant still cold
    plant = tmp_path / "sim_4567" / "plant.plant_tick-120.py311.nbi"
    plant.parent.mkdir()
    plant.write_bytes(b"")
    assert not precompile.cache_is_cold()
    assert precompile.start() is None  # warm: no second process
    precompile.finish(None)  # nothing to wait for
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert not precompile.cache_is_cold()  # numba's default place: not judged


def test_the_second_process_compiles_the_plant_into_the_cache(tmp_path: Path) -> None:
    # an empty cache of its own (about 20 s of compiling on 2 cores): cold before, and after
    # the second process's run the plant's and the link's kernels are in it
    cache = tmp_path / "numba"
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    assert next(cache.rglob("*.nbi"), None) is None
    proc = subprocess.run([sys.executable, "-m", "hitl_bridge.experiments.precompile"],
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = {f.name.split("-")[0] for f in cache.rglob("*.nbi")}
    # the plant's, then the link's: the bridge's actuator reader, its framer's scan, the
    # channel map, and the stand-in's answer packer (a bridge that never stepped has none)
    for kernel in ("plant.plant_tick", "sensors.sample_kernel", "hil._actuator_read",
                   "wire.scan_frames", "outputs.decode_kernel", "hil._hil_actuator_kernel"):
        assert kernel in names, (kernel, sorted(names))


def test_one_second_process_at_a_time(monkeypatch: pytest.MonkeyPatch,
                                      tmp_path: Path) -> None:
    # parallel runs on a cold cache (a campaign's workers, pytest-xdist): the first takes
    # the lock and starts the second process, the others compile on their own
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    lock = tmp_path / precompile.LOCK
    lock.write_text("1")
    assert precompile.start() is None
    old = time.time() - precompile.TIMEOUT_S - 10  # a dead run's lock: taken over
    os.utime(lock, (old, old))
    assert precompile._take_lock(tmp_path)
    assert not precompile._take_lock(tmp_path)  # now held
    precompile._release(tmp_path)
    assert not lock.exists()


def test_a_failed_build_ends_the_second_process(monkeypatch: pytest.MonkeyPatch,
                                                tmp_path: Path) -> None:
    import hitl_bridge.experiments.fly as fly

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"])
    try:
        monkeypatch.setattr(precompile, "start", lambda: sleeper)

        def broken(sc: object) -> object:
            raise ValueError("a broken scenario")

        monkeypatch.setattr(fly, "build", broken)
        with pytest.raises(ValueError, match="a broken scenario"):
            fly._build_compiled(object(), in_process=True)  # type: ignore[arg-type]
        assert sleeper.poll() is not None  # ended and reaped, not left compiling
    finally:
        if sleeper.poll() is None:
            sleeper.kill()
            sleeper.wait()


def test_a_tcp_run_starts_no_second_process(monkeypatch: pytest.MonkeyPatch) -> None:
    # over TCP the autopilot compiles in its own process: nothing to share the work with
    import hitl_bridge.experiments.fly as fly

    def no_start() -> None:
        raise AssertionError("started")

    monkeypatch.setattr(precompile, "start", no_start)
    built = object()
    monkeypatch.setattr(fly, "build", lambda sc: built)
    assert fly._build_compiled(object(), in_process=False) is built  # type: ignore[arg-type]
