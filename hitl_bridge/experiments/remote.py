"""A scenario flown over real TCP between two processes (``link: {mode: tcp}``).

This process holds the plant and a :class:`~hitl_bridge.bridge.lockstep.SimBridge` listening on
``tcpin://127.0.0.1:0``; a subprocess runs ``hitl-bridge autopilot --connect ... --scenario
FILE --log PATH`` (the stand-in autopilot and its commander built from the same scenario by
:func:`hitl_bridge.experiments.runner.build`). Each side logs what only it knows, both keyed by
the tick's ``time_us`` (the HIL_SENSOR clock):

* the bridge side (:data:`BRIDGE_COLUMNS`): the truth the tick's HIL messages were made from,
  rotor thrusts, wind and battery after the step;
* the autopilot side (:data:`AUTOPILOT_COLUMNS`): references, estimates, flight mode, mission
  phase, commanded moments/thrusts and actuator commands.

:func:`merge_logs` joins them into a :class:`~hitl_bridge.experiments.runner.RunLog` with the
columns of an in-process run. Both sides fill their rows with the one definition of a log row,
:func:`hitl_bridge.experiments.runner.record`, and keep only their own columns.

``realtime``: the bridge paces the lockstep at 1x wall clock (absolute deadlines). How late each
tick went out after its deadline is measured (:class:`PacingStats`): a tick sent more than one
physics period late is a *late step*; the bridge's own ``timeouts`` counter counts actuator
waits longer than ``timeout_s``.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.bridge.lockstep import SimBridge
from hitl_bridge.core.measurements import ActuatorInputs, GroundTruth
from hitl_bridge.core.paths import REPO_ROOT
from hitl_bridge.experiments.columns import COL, COLUMNS
from hitl_bridge.experiments.runner import Run, RunLog, record
from hitl_bridge.mavlink.transport import Transport
from hitl_bridge.standin.autopilot_peer import AutopilotPeer

if TYPE_CHECKING:
    from hitl_bridge.sim.plant import Plant

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: columns only the autopilot process knows (the rest of COLUMNS are the bridge's)
AUTOPILOT_COLUMNS: tuple[str, ...] = (
    "roll_ref_deg", "pitch_ref_deg", "yaw_ref_deg",
    "roll_est_deg", "pitch_est_deg", "yaw_est_deg",
    "north_est_m", "east_est_m", "down_est_m", "airspeed_est_m_s",
    "vtol_state", "mission_phase", "armed", "landed",
    "throttle_1", "throttle_2", "throttle_3", "throttle_4", "throttle_pusher",
    "aileron_deg", "ruddervator_right_deg", "ruddervator_left_deg",
    "moment_cmd_x_n_m", "moment_cmd_y_n_m", "moment_cmd_z_n_m",
    "thrust_rw_cmd_n", "thrust_fw_cmd_n", "allocator_saturated", "q_bar_pa",
)
BRIDGE_COLUMNS: tuple[str, ...] = tuple(c for c in COLUMNS if c not in AUTOPILOT_COLUMNS)
_AP_IDX = np.array([COL[c] for c in AUTOPILOT_COLUMNS])
_BR_IDX = np.array([COL[c] for c in BRIDGE_COLUMNS])


class _Rows:
    """A growing float64 table of rows of ``COLUMNS`` with an integer time key."""

    def __init__(self, capacity: int) -> None:
        self.log = RunLog.allocate(max(capacity, 16))
        self.time_us = np.zeros(self.log.data.shape[0], dtype=np.int64)

    def next_row(self, time_us: int) -> RunLog:
        """Make room for one more row (keyed ``time_us``); ``record`` fills it."""
        if self.log.n == self.log.data.shape[0]:
            extra = RunLog.allocate(self.log.data.shape[0])
            self.log.data = np.vstack([self.log.data, extra.data])
            self.time_us = np.concatenate([self.time_us, np.zeros_like(self.time_us)])
        self.time_us[self.log.n] = time_us
        return self.log

    def clear(self) -> None:
        self.log.data[:] = np.nan
        self.log.n = 0


def _dummy_truth(time_us: int) -> GroundTruth:
    """A placeholder truth for :func:`record` on the autopilot side (whose truth columns are
    discarded): the autopilot process never sees the plant's state."""
    z = np.zeros(3)
    return GroundTruth(time_us=time_us, pos_ned_m=z, vel_ned_m_s=z,
                       q_wxyz=np.array([1.0, 0.0, 0.0, 0.0]), omega_frd_rad_s=z,
                       accel_frd_m_s2=z, lat_deg=0.0, lon_deg=0.0, alt_msl_m=0.0,
                       air_vel_frd_m_s=z, airspeed_m_s=0.0, indicated_airspeed_m_s=0.0,
                       alpha_rad=0.0, beta_rad=0.0, on_ground=False)


# ---------------------------------------------------------------------- autopilot process
class LoggingPeer(AutopilotPeer):
    """:class:`AutopilotPeer` around ``run.autopilot`` that logs :data:`AUTOPILOT_COLUMNS`
    after every control step (:meth:`AutopilotPeer._stepped`), keyed by the HIL_SENSOR
    ``time_usec``. A new connection (a new
    epoch of the bridge, time from 0 again) starts the log afresh."""

    def __init__(self, run: Run, link: str | Transport, log_path: str | Path) -> None:
        super().__init__(run.autopilot, link, reset_kwargs=run.autopilot_reset)
        self.run_ = run
        self.log_path = Path(log_path)
        n = int(round(run.scenario.duration_s * run.sim.physics_rate_hz)) + 16
        self.rows = _Rows(n)
        self._log_truth = _dummy_truth(0)
        self._fresh = False

    def _on_connect(self) -> None:
        super()._on_connect()
        self._fresh = True  # cleared at the epoch's first step: an idle reconnect keeps it

    def _stepped(self, t: int) -> None:
        if self._fresh:
            self._fresh = False
            self.rows.clear()
        self._log_truth.time_us = t
        record(self.rows.next_row(t), self.run_, self._log_truth, self.autopilot.last_inputs)

    def write_log(self) -> None:
        """``time_us`` and the autopilot columns as CSV (9 significant digits)."""
        n = self.rows.log.n
        data = self.rows.log.data[:n][:, _AP_IDX]
        with self.log_path.open("w") as fh:
            fh.write("time_us," + ",".join(AUTOPILOT_COLUMNS) + "\n")
            for t_us, row in zip(self.rows.time_us[:n], data, strict=True):
                fh.write(str(int(t_us)) + "," + ",".join(f"{v:.9g}" for v in row) + "\n")


def read_autopilot_log(path: str | Path) -> tuple[NDArray[np.int64], F64]:
    """(time_us, rows of AUTOPILOT_COLUMNS) from a :meth:`LoggingPeer.write_log` file."""
    raw = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if raw.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, len(AUTOPILOT_COLUMNS)))
    return raw[:, 0].astype(np.int64), raw[:, 1:]


def run_autopilot(args: argparse.Namespace) -> int:
    """``hitl-bridge autopilot --scenario FILE [--log PATH]``: the scenario's autopilot and
    commander (the same :func:`build` as an in-process run) as the SITL peer, until SIGTERM;
    the log is written at the end."""
    from hitl_bridge.core.cli_args import open_or_usage_error, stop_on_signals
    from hitl_bridge.experiments.runner import build
    from hitl_bridge.experiments.scenario import load_scenario
    from hitl_bridge.mavlink.transport import open_transport
    from hitl_bridge.standin.autopilot_peer import warm_up

    transport = open_or_usage_error("autopilot", lambda: open_transport(args.connect))
    assert isinstance(transport, Transport)
    try:
        sc = load_scenario(args.scenario, controller=args.controller, seed=args.seed)
        run = build(sc)
    except Exception:
        transport.close()
        raise
    warm_up(run.autopilot)
    log_path = args.log if args.log else Path(args.scenario).with_suffix(".autopilot.csv")
    peer = LoggingPeer(run, transport, log_path)
    print(f"autopilot: {sc.name} with {sc.controller} (estimator {sc.estimator}), "
          f"connecting to {args.connect}", flush=True)
    try:
        with stop_on_signals() as stopped:
            counters = peer.run(stop=stopped)
    finally:
        peer.close()
        peer.write_log()
    print(f"autopilot: {counters['connections']} connection(s), {counters['sensors_in']} "
          f"sensor steps, {peer.rows.log.n} rows -> {log_path}", flush=True)
    return 0


# ---------------------------------------------------------------------- bridge process
@dataclass
class PacingStats:
    """How late (s) each locked tick was sent after its real-time deadline."""

    lateness_s: F64
    n: int = 0

    def add(self, late_s: float) -> None:
        if self.n < self.lateness_s.size:
            self.lateness_s[self.n] = late_s
            self.n += 1

    def summary(self, dt_s: float) -> dict[str, float | int]:
        x = self.lateness_s[: self.n]
        if x.size == 0:
            return {"ticks": 0}
        return {
            "ticks": int(x.size),
            "late_steps": int(np.count_nonzero(x > dt_s)),  #: sent > 1 period late
            "late_p50_ms": float(np.percentile(x, 50) * 1e3),
            "late_p99_ms": float(np.percentile(x, 99) * 1e3),
            "late_max_ms": float(x.max() * 1e3),
        }


class LoggingBridge(SimBridge):
    """:class:`SimBridge` that logs :data:`BRIDGE_COLUMNS` at every plant step (the truth
    the tick was sent with, keyed by its ``time_us``) and measures the real-time pacing."""

    def __init__(self, run: Run, link: str, **kw: Any) -> None:
        plant = run.plant
        super().__init__(plant, link, reset=lambda p: p.reset(**run.plant_reset), **kw)
        n = int(round(run.scenario.duration_s * run.sim.physics_rate_hz)) + 16
        self.run_ = run
        self.rows = _Rows(n)
        self.pacing = PacingStats(np.zeros(n))

    def _new_epoch(self, now: float) -> None:
        super()._new_epoch(now)
        self.rows.clear()

    def _send(self, now: float) -> None:
        if self.locked and self.speed_factor is not None:
            self.pacing.add(now - self._send_at)
        super()._send(now)

    def _step(self, u: ActuatorInputs) -> None:
        truth = self.plant.truth()
        super()._step(u)
        record(self.rows.next_row(truth.time_us), self.run_, truth, u)


def merge_logs(bridge_time_us: NDArray[np.int64], bridge: F64, ap_time_us: NDArray[np.int64],
               ap: F64) -> RunLog:
    """One row per bridge row (n, len(COLUMNS)); the autopilot's columns (m, len(AP cols))
    joined by equal ``time_us`` (NaN where the autopilot has no row, e.g. pre-lock steps)."""
    out = RunLog(bridge.copy(), bridge.shape[0])
    out.data[:, _AP_IDX] = np.nan
    if ap_time_us.size:
        order = np.argsort(ap_time_us, kind="stable")
        keys = ap_time_us[order]
        pos = np.searchsorted(keys, bridge_time_us)
        pos_c = np.minimum(pos, keys.size - 1)
        hit = keys[pos_c] == bridge_time_us
        out.data[np.ix_(np.nonzero(hit)[0], _AP_IDX)] = ap[order[pos_c[hit]]]
    return out


def fly_tcp(run: Run, out: Path, scenario_file: Path, *, progress: bool = False,
            connect_timeout_s: float = 120.0, stop: Callable[[], bool] | None = None,
            on_progress: Callable[[Plant], None] | None = None,
            ) -> tuple[RunLog, dict[str, Any]]:
    """Fly ``run`` with its autopilot in a subprocess over TCP (module doc). Returns the merged
    log and the link summary (the bridge's counters, the pacing, the autopilot's exit code).
    ``stop()``, checked every scheduler pass: when true the run ends there (the summary's
    ``stopped_early`` is then true). ``on_progress(plant)``: called after every pass.

    Raises ``RuntimeError`` if the autopilot does not connect within ``connect_timeout_s``,
    exits early or disconnects (a reconnect would start a new epoch mid-run)."""
    sc = run.scenario
    n = int(round(sc.duration_s * run.sim.physics_rate_hz))
    speed = 1.0 if sc.link.realtime else None
    bridge = LoggingBridge(run, "tcpin://127.0.0.1:0", speed_factor=speed, prelock_speed=0,
                           tlog=out / "link.tlog",
                           status_interval_s=10.0 if progress else 1e9)
    port = getattr(bridge.transport, "port", None)
    ap_log = out / "autopilot_log.csv"
    cmd = [sys.executable, "-m", "hitl_bridge", "autopilot", "--connect",
           f"tcp://127.0.0.1:{port}", "--scenario", str(scenario_file),
           "--seed", str(sc.seed), "--log", str(ap_log)]
    ap_out = (out / "autopilot.out").open("w")
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=ap_out, stderr=subprocess.STDOUT)
    t0 = time.monotonic()
    stopped = False
    try:
        while bridge.counters.steps < n:
            if stop is not None and stop():
                stopped = True
                break
            bridge.service(0.05)
            if on_progress is not None:
                on_progress(run.plant)
            if bridge.counters.disconnects:
                raise RuntimeError(f"the autopilot disconnected at sim {bridge.sim_time_s:.3f}"
                                   f" s (see {out / 'autopilot.out'})")
            if proc.poll() is not None:
                raise RuntimeError(f"the autopilot exited with {proc.returncode} "
                                   f"(see {out / 'autopilot.out'})")
            if bridge.counters.epochs == 0 and time.monotonic() - t0 > connect_timeout_s:
                raise RuntimeError(f"the autopilot did not connect in {connect_timeout_s:g} s")
        summary = bridge.summary()
    finally:
        # the autopilot first: with the bridge closed first it would reconnect to the
        # listener's backlog and start an empty epoch
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        bridge.close()
        ap_out.close()
    summary["mode"] = "tcp"
    summary["stopped_early"] = stopped
    summary["realtime"] = sc.link.realtime
    summary["autopilot_returncode"] = proc.returncode
    summary["pacing"] = bridge.pacing.summary(run.plant.dt_s)
    ap_t, ap_rows = read_autopilot_log(ap_log)
    br = bridge.rows
    merged = merge_logs(br.time_us[: br.log.n], br.log.data[: br.log.n], ap_t, ap_rows)
    summary["rows_without_autopilot"] = int(np.count_nonzero(
        ~np.isfinite(merged.data[:, COL["vtol_state"]])))
    if not math.isfinite(float(np.nanmax(np.abs(merged.data[:, COL["roll_deg"]])))):
        log.warning("tcp run: no finite attitude in the merged log")
    return merged, summary
