"""``hitl-bridge sitl --px4 PATH [--instances N]``: plants and PX4 SITL instances together.

Instance ``i`` (0 <= i < N) is one plant, one :class:`~hitl_bridge.bridge.lockstep.SimBridge`
listening on TCP ``port + i`` (4560 + i by default) and one PX4 started by
:mod:`.px4_launch` as PX4 instance ``port - 4560 + i`` (MAV_SYS_ID = instance + 1, API port
14540 + instance, ground station 14550). Each instance has a run directory (``--out``, with
``instance-i/`` below it when N > 1) holding

* ``summary.json``: the bridge's counters, PX4's exit and the files below;
* ``truth.csv``: the plant's true state (:data:`TRUTH_COLUMNS`) every :data:`TRUTH_EVERY`-th
  tick and at every tick where the ground contact changes: what the vehicle really did, as
  opposed to what PX4 believes;
* ``link.tlog``: every frame of the simulator link, both ways;
* ``px4.log``: PX4's console; ``px4-1.ulg``: PX4's ULog (``SDLOG_MODE 2``).

Order of events: every argument is checked and every simulator port bound before the first PX4
starts (a mistake leaves nothing running); the compiled kernels are loaded; then the PX4
instances start. Each bridge is served by its own thread (a lockstep wait on one PX4 must not
hold up another); the main thread watches the PX4 processes and the signals. PX4 exiting
before it answered the first HIL_SENSOR, not connecting within ``boot_timeout_s``, or naming
a parameter of the ``.params`` file unknown ends the run with one line (:class:`Px4LaunchError`).
At the end (duration, SIGINT/SIGTERM) each bridge keeps stepping its plant until its PX4 has
shut down (PX4 in lockstep needs its clock for that; the grace ends it otherwise).
"""

from __future__ import annotations

import csv
import json
import logging
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlsplit

import numpy as np

from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.bridge.px4_launch import (
    SIM_PORT_BASE,
    Px4Build,
    Px4LaunchError,
    Px4Process,
    check_param_names,
    param_env,
    speed_env,
)
from hitl_bridge.bridge.px4_params import Px4Param
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.mavlink.battery_link import plant_battery_frame
from hitl_bridge.mavlink.hil import HilSensorEncoder, hil_gps_frame, hil_state_quaternion_frame
from hitl_bridge.sim.plant import Plant

log = logging.getLogger(__name__)

TRUTH_COLUMNS = ("epoch", "time_s", "n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "vd_m_s",
                 "roll_deg", "pitch_deg", "yaw_deg", "airspeed_m_s", "on_ground", "armed")
#: truth.csv rate: every 5th 250 Hz tick = 50 Hz of sim time (plus every contact change)
TRUTH_EVERY = 5
_MODE_ARMED = 128  # HIL_ACTUATOR_CONTROLS.mode bit (MAV_MODE_FLAG_SAFETY_ARMED)


class RecordingBridge(SimBridge):
    """:class:`SimBridge` that writes the plant's true state to ``truth.csv`` (module doc)."""

    def __init__(self, plant: Plant, link: str, truth_path: Path, **kw: Any) -> None:
        super().__init__(plant, link, **kw)
        self._truth_file: IO[str] = truth_path.open("w", newline="")
        self._truth = csv.writer(self._truth_file)
        self._truth.writerow(TRUTH_COLUMNS)
        self._was_on_ground: bool | None = None
        self.armed = False
        self.ground_changes = 0

    def _new_epoch(self, now: float) -> None:
        super()._new_epoch(now)
        self.armed = False
        self._was_on_ground = None

    def _actuator_arrived(self, mode: int) -> None:
        self.armed = bool(mode & _MODE_ARMED)

    def _step(self, u: ActuatorInputs) -> None:
        super()._step(u)
        p = self.plant
        on = p.on_ground
        if p.tick % TRUTH_EVERY and on == self._was_on_ground:
            return
        if self._was_on_ground is not None and on != self._was_on_ground:
            self.ground_changes += 1
        self._was_on_ground = on
        t = p.truth()
        eul = np.degrees(p.euler_rad())
        self._truth.writerow((
            self.counters.epochs, f"{p.time_us * 1e-6:.3f}",
            *(f"{v:.3f}" for v in t.pos_ned_m), *(f"{v:.3f}" for v in t.vel_ned_m_s),
            *(f"{v:.2f}" for v in eul), f"{t.airspeed_m_s:.2f}", int(on), int(self.armed)))

    def close(self) -> None:
        super().close()
        if not self._truth_file.closed:
            self._truth_file.close()


def warm_up_plant(plant: Plant) -> None:
    """Load every compiled kernel of one tick (plant step, sensors, HIL encoders) on a
    throw-away plant: compiling them while PX4 boots (tens of seconds on a cold cache) would
    stall the real-time sensors PX4 boots on."""
    spare = Plant(plant.vehicle, plant.sim, np.random.default_rng(0))
    spare.reset(on_ground=True)
    buf = np.zeros(512, dtype=np.uint8)
    for _ in range(round(0.2 / spare.dt_s)):  # long enough for a GPS sample
        frame = spare.sample_sensors()
        off = HilSensorEncoder(0).frame_into(frame, buf, 0, 0, 1, 1)
        if frame.gps is not None:
            off = hil_gps_frame(frame.gps, buf, off, 0, 1, 1)
        off = hil_state_quaternion_frame(spare.truth_snapshot(), spare.truth(), buf, off, 0, 1, 1)
        plant_battery_frame(spare, buf, off, 0, 1, 1)
        spare.step(ActuatorInputs.zeros())


@dataclass
class Instance:
    """One plant + bridge + PX4 (module doc)."""

    index: int
    px4_instance: int
    out: Path
    bridge: RecordingBridge
    px4: Px4Process
    workdir: Path
    done: threading.Event = field(default_factory=threading.Event)  #: duration reached
    halt: threading.Event = field(default_factory=threading.Event)  #: stop serving
    booted_wall_s: float | None = None
    error: BaseException | None = None
    thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(getattr(self.bridge.transport, "port", 0))

    def serve(self, duration_s: float | None) -> None:
        end_us = None if duration_s is None else round(duration_s * 1e6)
        b = self.bridge
        try:
            while not self.halt.is_set():
                b.service(0.05)
                if end_us is not None and b.epoch and b.plant.time_us >= end_us:
                    self.done.set()  # keep stepping: PX4 needs its clock to shut down
        except BaseException as exc:  # reported by the main thread
            self.error = exc
            self.done.set()


@dataclass(frozen=True)
class SitlPx4Options:
    """What ``hitl-bridge sitl --px4`` was asked (checked by the caller)."""

    build: Px4Build
    instances: int
    host: str
    port: int
    out: Path
    params: Sequence[Px4Param]
    params_source: str | None
    speed_factor: float | None
    prelock_speed: float
    timeout_s: float
    duration_s: float | None
    boot_timeout_s: float
    stop_grace_s: float
    make_plant: Callable[[int], Plant]


def parse_listen(url: str) -> tuple[str, int]:
    """(host, port) of a ``tcpin://host:port`` whose port is PX4's 4560 + instance."""
    u = urlsplit(url)
    if u.scheme != "tcpin" or u.hostname is None or u.port is None:
        raise Px4LaunchError(f"--listen {url}: with --px4 a tcpin://HOST:PORT URL is needed")
    if u.port < SIM_PORT_BASE:
        raise Px4LaunchError(f"--listen {url}: PX4 connects to TCP {SIM_PORT_BASE} + its "
                             f"instance; the port must be >= {SIM_PORT_BASE}")
    return u.hostname, u.port


def _px4_env(opts: SitlPx4Options) -> dict[str, str]:
    import os

    env = param_env(opts.params)
    env.setdefault("PX4_PARAM_SDLOG_MODE", "2")  # ULog from boot until shutdown
    env["PX4_SIM_SPEED_FACTOR"] = speed_env(opts.speed_factor, os.environ)
    if opts.host not in ("127.0.0.1", "localhost", "0.0.0.0"):
        env["PX4_SIM_HOST_ADDR"] = opts.host
    return env


def _open_instances(opts: SitlPx4Options) -> list[Instance]:
    made: list[Instance] = []
    try:
        for i in range(opts.instances):
            out = opts.out if opts.instances == 1 else opts.out / f"instance-{i}"
            out.mkdir(parents=True, exist_ok=True)
            port = opts.port + i
            url = f"tcpin://{opts.host}:{port}"
            plant = opts.make_plant(i)
            try:
                bridge = RecordingBridge(
                    plant, url, out / "truth.csv", speed_factor=opts.speed_factor,
                    prelock_speed=opts.prelock_speed, timeout_s=opts.timeout_s,
                    tlog=out / "link.tlog")
            except OSError as exc:
                raise Px4LaunchError(f"simulator port {url}: {exc.strerror or exc}"
                                     + (" (another simulator or hitl-bridge sitl?)"
                                        if "in use" in str(exc) else "")) from None
            px4_instance = port - SIM_PORT_BASE
            workdir = Path(tempfile.mkdtemp(prefix=f"hitl-bridge-px4-{px4_instance}-"))
            px4 = Px4Process(opts.build, px4_instance, env=_px4_env(opts),
                             log_path=out / "px4.log", workdir=workdir,
                             grace_s=opts.stop_grace_s)
            (out / "px4.log").unlink(missing_ok=True)
            made.append(Instance(i, px4_instance, out, bridge, px4, workdir))
    except BaseException:
        for inst in made:
            inst.bridge.close()
            shutil.rmtree(inst.workdir, ignore_errors=True)
        raise
    return made


def _boot_failure(inst: Instance, opts: SitlPx4Options, now: float,
                  t0: float) -> Px4LaunchError | None:
    """Why instance ``inst`` failed to boot, or None (still booting or booted)."""
    b = inst.bridge
    if inst.booted_wall_s is None:
        rc = inst.px4.poll()
        if rc is not None:
            return Px4LaunchError(
                f"PX4 instance {inst.px4_instance} exited during boot (exit code {rc}); its "
                f"last lines: {inst.px4.last_line(2)}  [{inst.px4.log_path}]")
        if b.locked:
            inst.booted_wall_s = now - t0
            unknown = inst.px4.unknown_params(p.name for p in opts.params)
            if unknown:
                return Px4LaunchError(f"{opts.params_source}: PX4 does not know parameter "
                                      f"{unknown[0]} (PX4: Parameter {unknown[0]} not found)")
            print(f"sitl: instance {inst.index}: PX4 {inst.px4_instance} booted in "
                  f"{inst.booted_wall_s:.1f} s, lockstep on TCP {inst.port}; ground station "
                  f"UDP 14550, API udpin://0.0.0.0:{14540 + inst.px4_instance}", flush=True)
        elif now - t0 > opts.boot_timeout_s:
            where = ("connected, but sent no HIL_ACTUATOR_CONTROLS" if b.epoch
                     else f"did not connect to TCP {inst.port}")
            return Px4LaunchError(
                f"PX4 instance {inst.px4_instance} {where} within {opts.boot_timeout_s:g} s; "
                f"its last line: {inst.px4.last_line()}")
    return None


def _shut_down(insts: Sequence[Instance]) -> None:
    """Stop every PX4 while its bridge keeps stepping, then the bridges."""
    for inst in insts:
        if inst.bridge.epoch == 0:
            inst.px4.kill()  # never connected: nothing to save, nothing to step
        elif inst.thread is not None and inst.thread.is_alive():
            inst.px4.request_stop()
        else:
            inst.px4.stop_now(2.0)  # nothing steps its clock: the grace, shortened
    deadline = time.monotonic() + max(i.px4.grace_s for i in insts) + 5.0
    while any(i.px4.poll() is None for i in insts) and time.monotonic() < deadline:
        time.sleep(0.05)
    for inst in insts:
        inst.px4.kill()  # no-op when it exited
        inst.halt.set()
    for inst in insts:
        if inst.thread is not None:
            inst.thread.join(timeout=10)
        inst.bridge.close()


def _finish(inst: Instance, opts: SitlPx4Options) -> dict[str, Any]:
    ulogs = inst.px4.collect_ulogs(inst.out)
    shutil.rmtree(inst.workdir, ignore_errors=True)
    summary = inst.bridge.summary()
    rc = inst.px4.proc.returncode if inst.px4.proc is not None else None
    summary.update({
        "instance": inst.index,
        "px4_instance": inst.px4_instance,
        "sim_port": inst.port,
        "speed_factor": "max" if opts.speed_factor is None else opts.speed_factor,
        "px4": {"given": str(opts.build.given), "exit_code": rc, "killed": inst.px4.killed,
                "boot_wall_s": inst.booted_wall_s, "log": "px4.log",
                "ulogs": [u.name for u in ulogs]},
        "truth": {"file": "truth.csv", "ground_contact_changes": inst.bridge.ground_changes},
    })
    (inst.out / "summary.json").write_text(json.dumps(summary, indent=1, sort_keys=True,
                                                      default=str))
    return summary


def run_sitl_px4(opts: SitlPx4Options, stopped: Callable[[], bool]) -> int:
    """Run ``opts.instances`` plants with their PX4 until ``opts.duration_s`` of sim time in
    every instance or ``stopped()``; returns the exit code (0, or 1 when a PX4 exited on its
    own after booting). Raises :class:`Px4LaunchError` (one line) for a failed start, with
    nothing left running."""
    check_param_names(opts.build, opts.params, opts.params_source or "--px4-params")
    insts = _open_instances(opts)
    rc = 0
    failed = True
    try:
        warm_up_plant(insts[0].bridge.plant)
        for inst in insts:
            print(f"sitl: instance {inst.index}: listening on TCP {inst.port}; starting PX4 "
                  f"{inst.px4_instance} ({opts.build.describe()}), log {inst.px4.log_path}",
                  flush=True)
            inst.px4.start()  # from the main thread: PR_SET_PDEATHSIG follows the forker
            inst.thread = threading.Thread(target=inst.serve, args=(opts.duration_s,),
                                           name=f"sitl-{inst.index}", daemon=True)
            inst.thread.start()
        t0 = time.monotonic()
        while not stopped():
            now = time.monotonic()
            for inst in insts:
                if inst.error is not None:
                    raise inst.error
                failure = _boot_failure(inst, opts, now, t0)
                if failure is not None:
                    raise failure
                if inst.booted_wall_s is not None and inst.px4.poll() is not None:
                    log.error("sitl: PX4 instance %d exited (code %s) at sim %.1f s; its last "
                              "line: %s", inst.px4_instance, inst.px4.proc.returncode
                              if inst.px4.proc else None, inst.bridge.sim_time_s,
                              inst.px4.last_line())
                    rc = 1
            if rc or all(i.done.is_set() for i in insts):
                break
            time.sleep(0.05)
        failed = False
    finally:
        _shut_down(insts)
        if failed:  # the error goes up; the run directory keeps what there is
            for inst in insts:
                _finish(inst, opts)
    for inst in insts:
        s = _finish(inst, opts)
        px4 = s["px4"]
        print(f"{inst.bridge.summary_line()}; PX4 {inst.px4_instance} exit "
              f"{px4['exit_code']}{' (killed)' if px4['killed'] else ''}, "
              f"{len(px4['ulogs'])} ULog(s) in {inst.out}", flush=True)
    return rc

