"""The cold-cache compile on both cores (hitl_bridge.experiments.precompile, issue 13 item 3):
when it starts a second process, and that process's own run."""

from __future__ import annotations

import os
import subprocess
import sys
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


def test_the_second_process_compiles_the_plant_into_the_cache() -> None:
    # the package's own cache (set on import): the process loads what earlier tests compiled
    # (or compiles it, the first time), flies its lockstep ticks and exits 0; after it the
    # cache holds the plant's kernels
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "hitl_bridge.experiments.precompile"],
                          env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not precompile.cache_is_cold()
