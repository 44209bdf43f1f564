"""The stand-in autopilot as a vehicle QGroundControl and MAVSDK can watch and command.

:class:`StandInGcs` wires a :class:`~hitl_bridge.standin.gcs.GcsServer` (identity, telemetry,
commands, PARAM, MISSION, signing) to a running
:class:`~hitl_bridge.autopilot.autopilot.StandInAutopilot`:

* the autopilot's commander becomes a
  :class:`~hitl_bridge.autopilot.commander.commander.Commander` (modes, arming,
  take-off, transitions, landing, missions), the object the ground station's commands change;
* :meth:`StandInGcs.update` fills the :class:`~hitl_bridge.standin.gcs.VehicleView` from the
  autopilot's estimate (position, attitude, rates, airspeed), its commanded channels
  (SERVO_OUTPUT_RAW), and the battery the simulator reported over the link (the
  :class:`~hitl_bridge.standin.autopilot_peer.AutopilotPeer`'s ``battery``), then polls the server.
  It does so at most every ``poll_interval_s`` of WALL time, however fast the simulation runs,
  so heartbeats and telemetry follow the wall clock; call it after every control step and while
  idle (:func:`serve_peer` does);
* :func:`build_param_store` exposes the running controller's gains, the allocator's, the
  guidance's and the mission settings with the bounds of their dataclasses' ``num()`` fields; a
  PARAM_SET rebuilds the frozen dataclass and pushes it into the running object
  (``attitude.set_gains``, ``allocator.set_params``, ``guidance.p``, ``commander.p``).

The ``reference.type: ground_station`` scenario that flies it is
:mod:`hitl_bridge.experiments.ground_station`.

Threading: everything here runs in one thread (the GcsServer's rule); a test that flies it in
a background thread reads the plant through :attr:`GroundStationRun.snapshot`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.autopilot.allocation import AllocatorParams
from hitl_bridge.autopilot.autopilot import StandInAutopilot
from hitl_bridge.autopilot.commander.commander import Commander, CommanderParams, GeoPoint
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.core.atmosphere import isa
from hitl_bridge.mavlink.param_store import ParamStore, ParamType
from hitl_bridge.mavlink.transport import DEFAULT_GCS_URLS
from hitl_bridge.standin.autopilot_peer import AutopilotPeer
from hitl_bridge.standin.failure_injection import FailureInjection, FaultablePlant
from hitl_bridge.standin.gcs import (
    GcsServer,
    VehicleView,
    ViewExtras,
    commander_params,
    view_from_state,
)

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

#: PX4 SITL's ground-station links: QGroundControl and the API port (MAVSDK, MAVROS)
PX4_GCS_URLS: tuple[str, ...] = tuple(DEFAULT_GCS_URLS)
POLL_INTERVAL_S = 0.002  #: fastest wall-clock polling of the ground-station links
#: PWM the SERVO_OUTPUT_RAW reports: motors 1000..2000 µs for 0..1, servos 1500 +- 500 µs
PWM_MOTOR_MIN_US, PWM_MOTOR_MAX_US, PWM_SERVO_CENTER_US, PWM_SERVO_HALF_US = 1000, 2000, 1500, 500


# --------------------------------------------------------------------------- parameters
def _bounds(fld: dataclasses.Field[Any]) -> dict[str, Any]:
    kw: dict[str, Any] = {}
    meta = fld.metadata
    for key, is_min, excl in (("gt", True, True), ("ge", True, False),
                              ("lt", False, True), ("le", False, False)):
        if meta.get(key) is not None:
            kw["min_value" if is_min else "max_value"] = float(meta[key])
            kw["min_exclusive" if is_min else "max_exclusive"] = excl
    return kw


def _replace_path(obj: Any, path: tuple[str, ...], value: Any) -> Any:
    """A copy of the frozen dataclass ``obj`` with the field at ``path`` set to ``value``,
    every level's ``validate()`` run (its :class:`~hitl_bridge.core.config.Invalid` is a
    ValueError: the store then refuses the value)."""
    head = path[0]
    new_val = value if len(path) == 1 else _replace_path(getattr(obj, head), path[1:], value)
    out = dataclasses.replace(obj, **{head: new_val})
    validate = getattr(out, "validate", None)
    if callable(validate):
        validate()
    return out


def add_gains(store: ParamStore, prefixes: dict[tuple[str, ...], str],
              get: Callable[[], Any], put: Callable[[Any], None],
              skip: frozenset[str] = frozenset(),
              rename: dict[str, str] | None = None) -> list[str]:
    """Register the numeric fields of the frozen (nested) dataclass ``get()`` under
    ``prefixes[path_of_the_sub_dataclass] + FIELD`` (upper case, at most 16 characters); a set
    builds the replaced dataclass and hands it to ``put``. ``rename``: field name -> full
    parameter name, for names too long to read when cut to 16 characters. Sub-dataclasses
    without a prefix, booleans, optional (None) fields and field names in ``skip`` are not
    exposed. Returns the names registered."""
    names: list[str] = []

    def walk(obj: Any, path: tuple[str, ...]) -> None:
        prefix = prefixes.get(path)
        for fld in dataclasses.fields(obj):
            val = getattr(obj, fld.name)
            if dataclasses.is_dataclass(val):
                walk(val, (*path, fld.name))
                continue
            if prefix is None or fld.name in skip or isinstance(val, bool) \
                    or not isinstance(val, int | float):
                continue
            name = (rename or {}).get(fld.name) or (prefix + fld.name.upper())[:16]
            fpath = (*path, fld.name)
            is_int = isinstance(val, int)

            def getter(fpath: tuple[str, ...] = fpath) -> float:
                cur = get()
                for part in fpath:
                    cur = getattr(cur, part)
                return float(cur)

            def setter(value: float, fpath: tuple[str, ...] = fpath, is_int: bool = is_int
                       ) -> None:
                put(_replace_path(get(), fpath, int(value) if is_int else float(value)))

            store.add(name, getter, setter,
                      ptype=ParamType.INT32 if is_int else ParamType.REAL32,
                      description=".".join(fpath), **_bounds(fld))
            names.append(name)

    walk(get(), ())
    return names


#: parameter prefixes of each controller's gains (by sub-dataclass path)
CONTROLLER_PREFIXES: dict[str, dict[tuple[str, ...], str]] = {
    "fxtdo-fxtismc": {("controller",): "SMC_", ("observer",): "DO_",
                      ("reference_td",): "ATT_TD_", ("y_td",): "DO_TD_"},
    "ndi": {(): "NDI_", ("reference_td",): "ATT_TD_"},
    "ftdo-ntsmc": {(): "NTSMC_", ("observer",): "FTDO_", ("reference_td",): "ATT_TD_"},
}

#: guidance settings exposed, under PX4's name where PX4 has the same setting
GUIDANCE_PARAMS: tuple[tuple[str, str], ...] = (
    ("FW_AIRSPD_TRIM", "cruise_airspeed_m_s"),
    ("VT_ARSP_TRANS", "transition_fw_airspeed_m_s"),
    ("SI_VT_MC_ARSP", "transition_mc_airspeed_m_s"),
    ("MPC_TILTMAX_AIR", "max_tilt_deg"),
    ("MPC_XY_VEL_MAX", "max_horizontal_speed_m_s"),
    ("MPC_Z_VEL_MAX_UP", "max_climb_rate_m_s"),
    ("MPC_Z_VEL_MAX_DN", "max_descent_rate_m_s"),
    ("MPC_LAND_SPEED", "landing_descent_rate_m_s"),
    ("FW_R_LIM", "fw_roll_max_deg"),
    ("FW_P_LIM_MAX", "fw_pitch_max_deg"),
    ("SI_VT_B_PIT_MAX", "back_transition_pitch_max_deg"),
)


def build_param_store(autopilot: StandInAutopilot, commander: Commander,
                      sysid: int = 1) -> ParamStore:
    """The parameters a ground station sees (module doc). Read-only identity: MAV_SYS_ID,
    MAV_TYPE (22, VTOL fixed-rotor)."""
    store = ParamStore()
    store.add("MAV_SYS_ID", lambda: float(sysid), None, ptype=ParamType.INT32)
    store.add("MAV_TYPE", lambda: 22.0, None, ptype=ParamType.INT32)
    commander_params(store, commander)
    store.add_field("SI_MC_ACC_RAD", commander, "p", "acceptance_radius_mc_m")
    store.add_field("SI_BT_DIST", commander, "p", "back_transition_dist_m")
    # attitude law: whichever controller runs
    name = autopilot.controller_name
    att = autopilot.attitude
    set_gains = getattr(att, "set_gains", None)
    prefixes = CONTROLLER_PREFIXES.get(name)
    if prefixes is not None and callable(set_gains):
        add_gains(store, prefixes, lambda: att.gains,  # type: ignore[attr-defined]
                  set_gains, skip=frozenset({"h0_s", "r_yaw", "p", "q"}))
    else:
        log.warning("controller %s: no set_gains, its gains are not exposed", name)
    # allocator (eq. 57's gamma, the active-set iteration limit)
    alloc = autopilot.allocator

    def put_alloc(params: AllocatorParams) -> None:
        alloc.set_params(params)

    add_gains(store, {(): "CA_WLS_"}, lambda: alloc.params, put_alloc,
              skip=frozenset({"lift_thrust_rate_up_n_s", "lift_thrust_rate_down_n_s"}),
              rename={"max_iterations": "CA_WLS_ITER"})
    for pname, fld in GUIDANCE_PARAMS:
        store.add_field(pname, autopilot.guidance, "p", fld)
    return store


# --------------------------------------------------------------------------- the vehicle view
def servo_outputs_us(autopilot: StandInAutopilot) -> tuple[int, ...]:
    """SERVO_OUTPUT_RAW of the commanded channels (16 values, PX4 output order, µs): motors
    1000..2000 for 0..1 (1000 disarmed), servos 1500 +- 500 for -1..1 (1500 disarmed), 0 for
    unassigned channels."""
    controls = autopilot.controls() if autopilot.armed else np.zeros(16)
    out = [0] * 16
    for ch in autopilot.channel_map.config.channels:
        c = float(controls[ch.control])
        if not math.isfinite(c):
            c = 0.0
        if ch.input == "motor":
            c = min(max(c, 0.0), 1.0)
            out[ch.control] = round(PWM_MOTOR_MIN_US + (PWM_MOTOR_MAX_US - PWM_MOTOR_MIN_US) * c)
        else:
            c = min(max(c, -1.0), 1.0)
            out[ch.control] = round(PWM_SERVO_CENTER_US + PWM_SERVO_HALF_US * c)
    return tuple(out)


class StandInGcs:
    """The ground-station side of a running stand-in (module doc).

    ``links``: ground-station URLs (default PX4 SITL's two). ``peer``: where the battery
    readings come from (None: battery unknown). ``commander``: an existing Commander (e.g. one
    the run was built with); default a new one about the sim's home. ``signing_key``: None,
    32 bytes or a key file. Raises ValueError/OSError like :class:`GcsServer`.
    """

    def __init__(self, autopilot: StandInAutopilot, links: Sequence[str] = PX4_GCS_URLS, *,
                 peer: AutopilotPeer | None = None, commander: Commander | None = None,
                 commander_settings: CommanderParams | None = None,
                 signing_key: bytes | str | Path | None = None, sysid: int = 1,
                 poll_interval_s: float = POLL_INTERVAL_S,
                 plant: FaultablePlant | None = None) -> None:
        self.autopilot = autopilot
        self.peer = peer
        home = autopilot.sim.home
        origin = GeoPoint(home.lat_deg, home.lon_deg, home.alt_msl_m)
        if commander is None:
            commander = Commander(commander_settings or CommanderParams(), origin)
        else:
            commander.origin = origin
        self.commander = commander
        autopilot.commander = commander
        self.params = build_param_store(autopilot, commander, sysid)
        self.server = GcsServer(list(links), VehicleView(), commander, self.params,
                                sysid=sysid, signing_key=signing_key)
        # MAV_CMD_INJECT_FAILURE onto the plant, when this process holds it (``plant``)
        self.failure_injection = FailureInjection(plant)
        self.failure_injection.register(self.params)
        self.server.failure_injection = self.failure_injection
        self.poll_interval_s = poll_interval_s
        self._acc_mean: NDArray[np.float64] | None = None
        self._acc_var = np.zeros(3)
        self._next_poll_s = 0.0
        self._connections = peer.counters.connections if peer is not None else 0
        self.polls = 0

    @property
    def links(self) -> list[str]:
        return self.server.link_urls

    def vehicle_view(self) -> VehicleView:
        """The view of the autopilot's current estimate, outputs and battery."""
        ap = self.autopilot
        est = ap.last_estimate
        extra: ViewExtras = {"servo_output_us": servo_outputs_us(ap)}
        u = ap.last_inputs.values
        fw = ap.vtol_state != VtolState.MC
        extra["throttle"] = float(u[4]) if fw else float(np.mean(u[0:4]))
        bat = self.peer.battery if self.peer is not None else None
        if bat is not None:
            extra.update({"battery_voltage_v": bat.voltage_v,
                          "battery_current_a": bat.current_a,
                          "battery_remaining_pct": bat.remaining * 100.0
                          if math.isfinite(bat.remaining) else -1.0,
                          "battery_consumed_mah": bat.consumed_mah
                          if math.isfinite(bat.consumed_mah) else -1.0})
        frame = ap.last_frame
        if frame is not None and frame.imu is not None:
            # vibration: RMS of the accelerometer about its 1 s running mean, per axis
            a = np.asarray(frame.imu.accel_frd_m_s2, dtype=float)
            if self._acc_mean is None:
                self._acc_mean = a.copy()
            k = min(1.0, self.poll_interval_s)
            self._acc_mean += k * (a - self._acc_mean)
            self._acc_var += k * ((a - self._acc_mean) ** 2 - self._acc_var)
        extra["vibration_m_s2"] = np.sqrt(self._acc_var)
        sp, cmd = ap.last_setpoint, ap.last_command
        if sp is not None and ap.armed:
            extra["attitude_target_rad"] = np.asarray(sp.theta_d_rad, dtype=float).copy()
            extra["thrust_target"] = extra["throttle"]
        if cmd is not None and ap.armed:
            pos_t = np.asarray(cmd.pos_ned_m, dtype=float).copy()
            if ap.vtol_state != VtolState.MC:
                pos_t[:2] = math.nan  # FW flies towards the point, it does not hold it
            extra["pos_target_ned_m"] = pos_t
            if cmd.vel_ned_m_s is not None:
                vel_t = np.full(3, math.nan)
                vel_t[:2] = cmd.vel_ned_m_s[:2]
                extra["vel_target_ned_m_s"] = vel_t
        if est is None:
            return VehicleView(time_s=ap.time_s, **extra)
        temp_k, p_pa, rho = isa(float(est.alt_msl_m), ap.sim.isa_temperature_offset_k)
        extra.update({"pressure_hpa": p_pa * 0.01, "temperature_c": temp_k - 273.15,
                      "diff_pressure_hpa": 0.005 * rho * float(est.airspeed_m_s) ** 2})
        return view_from_state(self.commander, ap.time_s, est.pos_ned_m, est.vel_ned_m_s,
                               est.q_wxyz, est.omega_frd_rad_s, float(est.airspeed_m_s),
                               **extra)

    def update(self, now_wall_s: float | None = None) -> bool:
        """Refresh the view and poll the links if ``poll_interval_s`` of wall time passed
        since the last poll; returns whether it polled."""
        now = time.monotonic() if now_wall_s is None else now_wall_s
        if now < self._next_poll_s:
            return False
        self._next_poll_s = now + self.poll_interval_s
        if self.peer is not None and self.peer.counters.connections != self._connections:
            self._connections = self.peer.counters.connections
            self._new_epoch()
        self.server.vehicle = self.vehicle_view()
        self.server.poll(now)
        self.polls += 1
        return True

    def _new_epoch(self) -> None:
        """A new simulator connection restarted the vehicle (on the ground, time 0): the
        commander starts afresh (disarmed, Hold), keeping its settings, the mission, the
        geofence and the rally points, as PX4 keeps them across a reboot."""
        cm = self.commander
        mission, settings = list(cm.mission), cm.p
        fence, rally = cm.fence, list(cm.rally_ned_m)
        cm.__init__(settings, cm.origin)  # type: ignore[misc]
        cm.mission = mission
        cm.fence, cm.rally_ned_m = fence, rally  # kept like the mission (PX4's dataman)
        log.info("stand-in: new simulator epoch: commander reset (disarmed, Hold)")

    def summary(self) -> dict[str, Any]:
        return {"links": self.links, "polls": self.polls,
                "counters": self.server.counters.as_dict(),
                "bad_fields": self.server.guard.as_dict(),
                "link_counters": [self.server.link_counters(i).as_dict()
                                  for i in range(len(self.links))]}

    def close(self) -> None:
        self.server.close()


def serve_peer(peer: AutopilotPeer, gcs: StandInGcs | None, *,
               stop: Callable[[], bool] | None = None, poll_s: float = 0.005) -> dict[str, int]:
    """:meth:`AutopilotPeer.run` with the ground stations served between the simulator's
    frames (at least every ``poll_s`` of wall time, even while the simulator is silent)."""
    while not (stop is not None and stop()):
        peer.service(poll_s if gcs is None else min(poll_s, gcs.poll_interval_s))
        if gcs is not None:
            gcs.update()
    return peer.counters.as_dict()
