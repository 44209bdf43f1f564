"""The ground-station scenario (``reference.type: ground_station``): the plant and the
stand-in in one process, served to QGroundControl and MAVSDK.

:func:`fly_ground_station` flies it: the plant and the
stand-in in one process over the in-process HIL link (paced at ``speed_factor`` x real time),
on the ground at home, serving ground stations until stopped (SIGINT/SIGTERM), then writing
the run directory (summary.json, log.csv, link.tlog) like ``hitl-bridge fly``. The log is
streamed to disk in 10-s chunks, so a session of hours holds ~1 MB of it in memory
(measured: resident memory flat over 780 s of sim time; it grew by 110 MB before).

Threading: everything here runs in one thread (the GcsServer's rule); a test that flies it in
a background thread reads the plant through :attr:`GroundStationRun.snapshot`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.commander.commander import Commander, CommanderParams
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core.measurements import ActuatorInputs
from hitl_bridge.sim.plant import Plant
from hitl_bridge.standin.autopilot_peer import AutopilotPeer, warm_up
from hitl_bridge.standin.standin_gcs import POLL_INTERVAL_S, PX4_GCS_URLS, StandInGcs

if TYPE_CHECKING:  # imported where used: the run's modules load when a session starts
    from hitl_bridge.experiments.runner import Run, RunLog
    from hitl_bridge.experiments.scenario import Scenario

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: rows of the ground-station run log held in memory (10 s at 250 Hz), see _StreamingLog
LOG_CHUNK_ROWS = 2500


@dataclass(slots=True)
class Snapshot:
    """The plant's true state for an observer in another thread (copied each published tick):
    NED position m and velocity m/s from home, true airspeed m/s, ground contact, armed (the
    autopilot's outputs), VTOL state, sim time s, battery remaining 0..1."""

    time_s: float
    pos_ned_m: F64
    vel_ned_m_s: F64
    airspeed_m_s: float
    on_ground: bool
    armed: bool
    vtol_state: VtolState
    battery_remaining: float
    euler_rad: F64


@dataclass
class GroundStationRun:
    """Handles of a running ground-station scenario (for tests and callers in other threads):
    ``snapshot`` is replaced (never mutated) every ``snapshot_every`` plant steps; ``ready``
    is set once the GCS links are open; ``stop`` ends the run."""

    stop_event: threading.Event = dataclasses.field(default_factory=threading.Event)
    ready: threading.Event = dataclasses.field(default_factory=threading.Event)
    snapshot: Snapshot | None = None
    gcs: StandInGcs | None = None
    run: Run | None = None
    snapshot_every: int = 5


class _StreamingLog:
    """The run log of an interactive session (no known length) in constant memory: rows are
    recorded into a chunk of :data:`LOG_CHUNK_ROWS` (a :class:`RunLog`); a full chunk is
    appended to ``log.csv`` (flushed, so a session that is killed keeps its log up to the
    last whole chunk, ten seconds of sim time) and, as raw float64 rows, to a scratch file
    that :meth:`close` maps back for the summary's metrics and then removes. The CSV is
    byte-identical to :func:`~hitl_bridge.experiments.fly.write_csv` of the whole log."""

    def __init__(self, out_dir: Path, chunk_rows: int = 0) -> None:
        from hitl_bridge.experiments.columns import COLUMNS
        from hitl_bridge.experiments.runner import RunLog

        self.log = RunLog.allocate(chunk_rows or LOG_CHUNK_ROWS)
        self.rows = 0
        self._csv_path = out_dir / "log.csv"
        self._raw_path = out_dir / ".log.f64"
        self._csv = self._csv_path.open("w", newline="")
        self._writer = csv.writer(self._csv)
        self._writer.writerow(COLUMNS)
        self._raw = self._raw_path.open("wb")

    def reserve(self) -> None:
        """Make room for one more row."""
        if self.log.n >= self.log.data.shape[0]:
            self.flush()

    def flush(self) -> None:
        from hitl_bridge.experiments.runfiles import write_csv_rows

        lg = self.log
        if lg.n == 0:
            return
        rows = lg.data[: lg.n]
        write_csv_rows(self._csv, rows)
        self._raw.write(rows.tobytes())
        self._csv.flush()
        self._raw.flush()
        self.rows += lg.n
        lg.n = 0
        lg.data[:] = np.nan

    def close(self) -> RunLog:
        """Write what is left and return the whole log as a read-only :class:`RunLog` over
        the mapped scratch file (file-backed pages, not process memory)."""
        from hitl_bridge.experiments.columns import COLUMNS
        from hitl_bridge.experiments.runner import RunLog

        if self._csv.closed:
            raise ValueError("the log is already closed")
        self.flush()
        self._csv.close()
        self._raw.close()
        if self.rows == 0:
            self._raw_path.unlink(missing_ok=True)
            return RunLog(np.zeros((0, len(COLUMNS))), 0)
        data = np.memmap(self._raw_path, dtype=np.float64, mode="r",
                         shape=(self.rows, len(COLUMNS)))
        return RunLog(data, self.rows)

    def remove_scratch(self) -> None:
        self._raw_path.unlink(missing_ok=True)


def fly_ground_station(sc: Scenario, out_dir: str | Path, *,
                       links: Sequence[str] = PX4_GCS_URLS, speed_factor: float | None = 1.0,
                       signing_key: bytes | str | Path | None = None,
                       handle: GroundStationRun | None = None,
                       install_signals: bool | None = None) -> dict[str, Any]:
    """Fly a ``reference.type: ground_station`` scenario until stopped (``handle.stop_event``,
    SIGINT/SIGTERM when ``install_signals`` (default: when no handle is given), or the
    scenario's ``duration_s`` of sim time) and write its run directory; returns the summary.

    ``speed_factor``: 1.0 = real time (the scenario); None = as fast as the loop runs.
    """
    from hitl_bridge.bridge.lockstep import SimBridge
    from hitl_bridge.experiments.runfiles import jsonable
    from hitl_bridge.experiments.runner import build, record
    from hitl_bridge.experiments.summary import summarize, write_config
    from hitl_bridge.mavlink.transport import memory_pair

    h = handle if handle is not None else GroundStationRun()
    if install_signals is None:
        install_signals = handle is None
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cm = Commander(CommanderParams())
    run = build(sc, commander=cm)
    # the run log's mission-phase column and summary key belong to the paper's mission
    run.commander = None
    h.run = run
    write_config(sc, run, out)
    plant, ap = run.plant, run.autopilot
    a, b = memory_pair(f"gcs-{id(h)}", max_bytes=1 << 22)

    def reset(p: Plant) -> None:
        p.reset(**run.plant_reset)

    bridge = SimBridge(plant, a, tlog=out / "link.tlog", reset=reset, speed_factor=speed_factor,
                       status_interval_s=30.0)
    peer = AutopilotPeer(ap, b, reset_kwargs=run.autopilot_reset)
    # Load every compiled kernel now: the ground stations are served from this thread, so a
    # first take-off that compiled the MC loop (seconds, on a cold cache) would let the
    # ground station's command time out.
    warm_up(ap)
    spare = Plant(plant.vehicle, plant.sim, np.random.default_rng(0))
    spare.reset(on_ground=True)
    spare.sample_sensors()
    spare.step(ActuatorInputs.zeros())
    gcs: StandInGcs | None = None
    log_stream = _StreamingLog(out)
    end_us = round(sc.duration_s * 1e6)
    t0 = time.perf_counter()
    old_handlers: dict[int, Any] = {}
    try:
        gcs = StandInGcs(ap, links, peer=peer, commander=cm, signing_key=signing_key,
                         plant=plant)
        h.gcs = gcs
        if install_signals:
            import signal

            def on_signal(signum: int, frame: FrameType | None) -> None:
                log.info("signal %d: stopping", signum)
                h.stop_event.set()

            for sig in (signal.SIGINT, signal.SIGTERM):
                old_handlers[int(sig)] = signal.signal(sig, on_signal)
        log.info("ground station scenario %s: serving %s", sc.name, ", ".join(gcs.links))
        h.ready.set()
        truth = None
        stop = h.stop_event.is_set
        while not stop():
            peer.service(0.0)
            stepped = bridge.service(POLL_INTERVAL_S)
            if stepped:
                if truth is not None:
                    log_stream.reserve()
                    record(log_stream.log, run, truth, ap.last_inputs)
                truth = plant.truth()
                if plant.tick % h.snapshot_every == 0:
                    h.snapshot = Snapshot(
                        time_s=plant.time_us * 1e-6, pos_ned_m=truth.pos_ned_m.copy(),
                        vel_ned_m_s=truth.vel_ned_m_s.copy(), airspeed_m_s=truth.airspeed_m_s,
                        on_ground=bool(truth.on_ground), armed=bool(ap.armed),
                        vtol_state=ap.vtol_state, battery_remaining=plant.battery.remaining,
                        euler_rad=np.asarray(plant.euler_rad(), dtype=float).copy())
                if plant.time_us >= end_us:
                    break
            gcs.update()
        if truth is not None:  # the last tick's row (rows are recorded one step late)
            log_stream.reserve()
            record(log_stream.log, run, truth, ap.last_inputs)
        link = bridge.summary()
        link["peer"] = peer.counters.as_dict()
        link["peer_bad_fields"] = peer.guard.as_dict()
        link["mode"] = "loopback"
        link["gcs"] = gcs.summary()
    except BaseException:
        log_stream.close()  # log.csv holds every row up to the failure
        log_stream.remove_scratch()
        raise
    finally:
        if old_handlers:
            import signal

            for signum, old in old_handlers.items():
                signal.signal(signum, old)
        bridge.close()
        peer.close()
        if gcs is not None:
            gcs.close()
    whole = log_stream.close()
    wall = time.perf_counter() - t0
    try:
        summary = summarize(sc, run, whole, wall, link)  # with the faults section
    finally:
        del whole  # the mapping, before its file goes
        log_stream.remove_scratch()
    summary["stopped_by"] = "duration" if plant.time_us >= end_us else "stop"
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2,
                                                 sort_keys=True) + "\n")
    return summary
