"""Loopback: the plant and the stand-in autopilot in one process, one thread, deterministic.

``codec=True``: :class:`~hitl_bridge.bridge.lockstep.SimBridge` and
:class:`~hitl_bridge.standin.autopilot_peer.AutopilotPeer` over a ``memory://`` pair: the same
code, the same bytes as ``hitl-bridge sitl`` + ``hitl-bridge autopilot --connect`` over TCP, so
both give the same result bit for bit for the same seed (the autopilot sees only float32 wire
values either way). The scheduler is stepped by hand (bridge, peer, bridge, ...), so nothing
depends on thread timing.

``codec=False``: the objects are handed over directly (``plant.sample_sensors()`` ->
``autopilot.step`` -> channel map -> ``plant.step``): the same loop without MAVLink encoding,
framing, transport and decoding, for ``loopback_realtime_factor_nocodec``. Its result differs
from the codec run in the last bits (float64 instead of float32 sensor values).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hitl_bridge.autopilot.autopilot import (
    AutopilotParams,
    AutopilotReset,
    Commander,
    FixedCommander,
    StandInAutopilot,
)
from hitl_bridge.autopilot.guidance import NavCommand
from hitl_bridge.bridge.lockstep import SimBridge, load_channel_map, reset_on_ground
from hitl_bridge.core import config
from hitl_bridge.core.params import SimParams, VehicleParams
from hitl_bridge.core.paths import (
    DEFAULT_AUTOPILOT,
    DEFAULT_SIM,
    DEFAULT_VEHICLE,
    REPO_ROOT,
    controller_config,
    resolve_config,
)
from hitl_bridge.mavlink.mav import TlogWriter
from hitl_bridge.mavlink.transport import memory_pair
from hitl_bridge.sim.plant import Plant
from hitl_bridge.standin.autopilot_peer import AutopilotPeer

DEFAULT_CONTROLLER = "fxtdo_fxtismc"


def build_plant(vehicle: str | Path = DEFAULT_VEHICLE, sim: str | Path = DEFAULT_SIM,
                seed: int = 0) -> Plant:
    """The plant with its default wind model and sensors, seeded, at rest on the ground."""
    v = config.load(resolve_config(vehicle), VehicleParams)
    s = config.load(resolve_config(sim), SimParams)
    plant = Plant(v, s, np.random.default_rng(seed))
    reset_on_ground(plant)
    return plant


def build_autopilot(vehicle: str | Path = DEFAULT_VEHICLE, sim: str | Path = DEFAULT_SIM,
                    autopilot: str | Path = DEFAULT_AUTOPILOT,
                    controller: str = DEFAULT_CONTROLLER, *, hover_alt_m: float | None = None,
                    estimator: str | None = None) -> StandInAutopilot:
    """The stand-in autopilot. ``hover_alt_m``: hold position at that height above home
    (the "RW hover" scenario) instead of flying the paper's mission. ``estimator``: override
    the config's ("sensors" or "ideal")."""
    v = config.load(resolve_config(vehicle), VehicleParams)
    s = config.load(resolve_config(sim), SimParams)
    p = config.load(resolve_config(autopilot), AutopilotParams)
    if estimator is not None:
        if estimator not in ("sensors", "ideal"):
            raise ValueError(f"estimator must be 'sensors' or 'ideal', got {estimator!r}")
        p = dataclasses.replace(p, estimator=estimator)  # type: ignore[arg-type]
    commander: Commander | None = None
    if hover_alt_m is not None:
        commander = FixedCommander(NavCommand(pos_ned_m=np.array([0.0, 0.0, -hover_alt_m])))
    return StandInAutopilot(v, s, p, controller_config(controller), commander=commander)


@dataclass(slots=True)
class LoopbackResult:
    steps: int
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float
    summary: dict[str, Any] = field(default_factory=dict)


def run_loopback(plant: Plant, autopilot: StandInAutopilot, duration_s: float, *,
                 codec: bool = True, tlog_path: str | Path | TlogWriter | None = None,
                 on_tick: Callable[[Plant, StandInAutopilot], None] | None = None,
                 reset: Callable[[Plant], None] = reset_on_ground,
                 autopilot_reset: AutopilotReset | None = None,
                 stop: Callable[[], bool] | None = None) -> LoopbackResult:
    """Fly ``duration_s`` of sim time in one thread; ``on_tick(plant, autopilot)`` after each
    plant step. The plant is re-initialised by ``reset`` first (as every SITL epoch is).
    ``tlog_path`` (codec only): every frame of the autopilot link. Returns the counters (the
    bridge's :meth:`~SimBridge.summary` with the codec, a minimal one without).
    ``autopilot_reset``: keyword arguments of ``autopilot.reset`` (the initial flight mode,
    trim), applied at the start as the peer applies them at each connection. ``stop()``,
    checked after each plant step: when true the run ends there (``steps`` says how far)."""
    n_steps = round(duration_s * 1e6) // plant.dt_us
    if codec:
        a, b = memory_pair("loopback", max_bytes=1 << 22, threaded=False)
        bridge = SimBridge(plant, a, tlog=tlog_path, reset=reset, speed_factor=None,
                           status_interval_s=1e9)
        peer = AutopilotPeer(autopilot, b, reset_kwargs=autopilot_reset)
        t0 = time.perf_counter()
        try:
            bridge.service(0.0)  # sees the connection: epoch 1, waits for the hello
            while bridge.counters.steps < n_steps:
                peer.service(0.0)
                if bridge.service(0.0):
                    if on_tick is not None:
                        on_tick(plant, autopilot)
                    if stop is not None and stop():
                        break
            n_steps = bridge.counters.steps
            wall = time.perf_counter() - t0
            summary = bridge.summary()
            summary["peer"] = peer.counters.as_dict()
        finally:
            bridge.close()
            peer.close()
    else:
        reset(plant)
        autopilot.reset(**(autopilot_reset or {}))
        channel_map = load_channel_map(plant)
        need_truth = autopilot.params.estimator == "ideal"
        t0 = time.perf_counter()
        for done in range(n_steps):
            frame = plant.sample_sensors()
            autopilot.step(plant.time_us, frame, plant.truth() if need_truth else None)
            armed = autopilot.armed
            controls = autopilot.controls() if armed else np.zeros(16)
            plant.step(channel_map.decode_actuators(controls, armed))
            if on_tick is not None:
                on_tick(plant, autopilot)
            if stop is not None and stop():
                n_steps = done + 1
                break
        wall = time.perf_counter() - t0
        summary = {"steps": n_steps}
    sim_s = n_steps * plant.dt_s
    return LoopbackResult(steps=n_steps, sim_time_s=sim_s, wall_time_s=wall,
                          realtime_factor=sim_s / wall if wall > 0 else float("inf"),
                          summary=summary)


def run_two_processes(seed: int, duration_s: float, *, autopilot_args: Sequence[str] = (),
                      sitl_args: Sequence[str] = (), workdir: str | Path,
                      timeout_s: float = 120.0) -> dict[str, Any]:
    """``hitl-bridge sitl`` and ``hitl-bridge autopilot --connect`` as two processes over TCP
    on loopback (an ephemeral port); returns the sitl summary (same keys as
    :meth:`SimBridge.summary`). The bridge holds tick 0 until the autopilot answers it
    (``--prelock-speed 0``), so the lock tick is 0 whatever the process start-up time.
    Raises ``RuntimeError`` if sitl fails or times out; both processes are ended in any case."""
    workdir = Path(workdir)
    summary = workdir / "sitl_summary.json"
    root = REPO_ROOT
    sitl = subprocess.Popen(
        [sys.executable, "-m", "hitl_bridge", "sitl", "--listen", "tcpin://127.0.0.1:0",
         "--seed", str(seed), "--duration", str(duration_s), "--prelock-speed", "0",
         "--speed", "max",
         "--summary-json", str(summary), *sitl_args],
        cwd=root, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ap: subprocess.Popen[bytes] | None = None
    try:
        port = None
        deadline = time.monotonic() + timeout_s
        assert sitl.stdout is not None
        while port is None and time.monotonic() < deadline:
            line = sitl.stdout.readline()
            if "(port " in line:
                port = int(line.split("(port ")[1].split(")")[0])
            elif not line and sitl.poll() is not None:
                break
        if port is None:
            raise RuntimeError("hitl-bridge sitl did not start listening")
        ap = subprocess.Popen(
            [sys.executable, "-m", "hitl_bridge", "autopilot", "--connect",
             f"tcp://127.0.0.1:{port}", *autopilot_args],
            cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        rc = sitl.wait(timeout=max(1.0, deadline - time.monotonic()))
        if rc != 0:
            raise RuntimeError(f"hitl-bridge sitl exited with {rc}")
    except subprocess.TimeoutExpired:
        raise RuntimeError("hitl-bridge sitl did not finish in time") from None
    finally:
        for p in (sitl, ap):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=10)
        if sitl.stdout is not None:
            sitl.stdout.close()
    result: dict[str, Any] = json.loads(summary.read_text())
    return result
