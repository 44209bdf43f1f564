"""The ground-station server: :class:`GcsServer`, the protocol handlers put together, and its poll.

Threading: one thread owns the server (``poll`` and the vehicle/commander it reads); pymavlink
keeps per-link sequence numbers and signing timestamps without locks (PROTOCOL.md).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import Commander
from hitl_bridge.mavlink.mav import MavEndpoint
from hitl_bridge.mavlink.param_store import ParamStore
from hitl_bridge.mavlink.transport import LinkCounters, open_transport
from hitl_bridge.mavlink.validate import InputGuard
from hitl_bridge.standin.gcs.commands import CommandHandling
from hitl_bridge.standin.gcs.links import LINK_RATES_HZ, GcsCounters, Link
from hitl_bridge.standin.gcs.missions import MissionProtocol
from hitl_bridge.standin.gcs.parameters import ParameterProtocol
from hitl_bridge.standin.gcs.signing import SigningCodec, load_signing_key, signing_timestamp
from hitl_bridge.standin.gcs.vehicle import VehicleView

log = logging.getLogger(__name__)

MAX_READS_PER_POLL = 16  #: transport reads per link per poll (bounds the time in poll)


class GcsServer(CommandHandling, ParameterProtocol, MissionProtocol):
    """Serves ground-station links for one vehicle. Call :meth:`poll` often (each control
    tick); it never blocks and does bounded work (see the ``*_PER_POLL`` constants).

    ``links``: transport URLs (see :func:`hitl_bridge.mavlink.transport.open_transport`).
    ``signing_key``: None (no signing), 32 key bytes, or a key file path
    (:func:`load_signing_key`). Raises ValueError for a bad URL or key, OSError if a port
    cannot be opened.
    """

    def __init__(self, links: list[str], vehicle: VehicleView, commander: Commander,
                 params: ParamStore, sysid: int = 1, compid: int = 1,
                 signing_key: bytes | str | Path | None = None,
                 modes: list[str] | None = None) -> None:
        if not 1 <= sysid <= 255 or not 1 <= compid <= 255:
            raise ValueError("sysid and compid must be 1..255 (QGC ignores 0)")
        self.vehicle = vehicle
        self.commander = commander
        self.params = params
        self.sysid, self.compid = sysid, compid
        self.counters = GcsCounters()
        self.guard = InputGuard("gcs")
        self._key = load_signing_key(signing_key) if signing_key is not None else None
        self._links = []
        try:
            for i, url in enumerate(links):
                ep = MavEndpoint(open_transport(url), sysid, compid)
                ep.mav = SigningCodec(sysid, compid)
                if self._key is not None:
                    s = ep.mav.signing
                    s.secret_key = self._key
                    s.sign_outgoing = True
                    s.link_id = i & 0xFF
                    s.timestamp = signing_timestamp(time.time())
                    log.info("%s: MAVLink 2 signing on", url)
                mode = modes[i] if modes is not None else ("normal" if i == 0 else "onboard")
                if mode not in LINK_RATES_HZ:
                    raise ValueError(f"link mode must be one of {sorted(LINK_RATES_HZ)}, got "
                                     f"{mode!r}")
                self._links.append(Link(url, ep, i, mode))
        except BaseException:
            self.close()
            raise
        self._upload = None
        self._manual_last_s = None
        self._fence = []
        self._rally = []
        self._last_mission_current = None
        self._last_state = (commander.armed, commander.mode)
        self.failure_injection = None  # set by the owner of the plant
        #: what the server acts on, by message id (the fuzz test sends extreme values of
        #: every field of each of these; commands: :data:`COMMAND_RULES`)
        self.handlers = {
            mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            mavlink2.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            mavlink2.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL: self._on_manual_control,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            mavlink2.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            mavlink2.MAVLINK_MSG_ID_MISSION_COUNT: self._on_mission_count,
            mavlink2.MAVLINK_MSG_ID_MISSION_ITEM_INT: self._on_mission_item,
            mavlink2.MAVLINK_MSG_ID_MISSION_ITEM: self._on_mission_item,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT: self._on_mission_request,
            mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST: self._on_mission_request,
            mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: self._on_mission_clear_all,
            mavlink2.MAVLINK_MSG_ID_MISSION_SET_CURRENT: self._on_mission_set_current,
            mavlink2.MAVLINK_MSG_ID_MISSION_ACK: lambda link, msg, now: None,
        }
        self._builders = {
            mavlink2.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            mavlink2.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink2.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            mavlink2.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT: self._mission_current,
            mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target_local_ned,
            mavlink2.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            mavlink2.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            mavlink2.MAVLINK_MSG_ID_VIBRATION: self._vibration,
            mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mavlink2.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
        }

    # ------------------------------------------------------------------ lifecycle
    @property
    def link_urls(self) -> list[str]:
        return [link.url for link in self._links]

    def link_counters(self, index: int) -> LinkCounters:
        """Framing counters (bytes, frames, bad CRCs, unknown ids, garbage) of link ``index``."""
        return self._links[index].ep.counters

    def close(self) -> None:
        for link in self._links:
            link.ep.close()

    def poll(self, now_wall_s: float) -> None:
        """Receive and answer what arrived, then send what is due at ``now_wall_s`` (a
        monotonic wall-clock time in seconds, e.g. ``time.monotonic()``)."""
        if self._key is not None:
            ts = signing_timestamp(time.time())
            for link in self._links:
                s = link.codec.signing
                s.timestamp = max(s.timestamp, ts)
        for link in self._links:
            for _ in range(MAX_READS_PER_POLL):
                frames = link.ep.recv_frames(0.0)
                if not frames:
                    break
                for frame in frames:
                    self._on_frame(link, frame, now_wall_s)
        self._check_manual_control(now_wall_s)
        self._send_events()
        self._check_upload(now_wall_s)
        for link in self._links:
            self._send_due(link, now_wall_s)
            self._send_params(link)

