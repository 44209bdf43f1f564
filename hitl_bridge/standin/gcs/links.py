"""The ground-station links and the dispatch of what arrives on them.

:class:`Link` is one transport with its mode ("normal": the QGroundControl link, "onboard": the
API link), its telemetry schedule and its parameter queue. :class:`LinkDispatch` is the base of
:class:`~hitl_bridge.standin.gcs.server.GcsServer`: it holds the state every protocol handler
shares (vehicle, commander, parameters, counters, the field guard, the links), sends on one link
or all of them, and decodes each frame (signature refusals counted by cause), drops our own
echoes and hands the message to its handler by message id.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import Commander, Severity
from hitl_bridge.mavlink.mav import IFLAG_SIGNED, STX_V1, MavEndpoint, MAVLinkMessage, RawFrame
from hitl_bridge.mavlink.param_store import ParamStore
from hitl_bridge.mavlink.validate import BadField, InputGuard
from hitl_bridge.standin.gcs.signing import SigningCodec
from hitl_bridge.standin.gcs.vehicle import VehicleView

log = logging.getLogger(__name__)

_M = mavlink2
# Messages the server streams and their default rates (Hz; 0 = off until requested), per link
# mode. "normal" (the QGroundControl link, UDP 14550) has the message set of PX4's mavlink
# "normal" mode at its rates, except the seven position/attitude streams that PX4 SITL's
# px4-rc.mavlink raises to 50 Hz: here 5-10 Hz, what QGroundControl needs (a Python server
# packing 50 Hz streams on two links costs the in-process loop more than it gives; a ground
# station wanting more asks with SET_MESSAGE_INTERVAL). "onboard" (the API link, UDP 14540) has
# PX4's onboard-mode rates. Measured on PX4 SITL (airframe 1040) through `hitl-bridge sitl`, in
# PX4's time; PX4's OPEN_DRONE_ID_*, PING, TIMESYNC, SYSTEM_TIME, ODOMETRY and HIGHRES_IMU are
# not sent (docs/px4_differences.md).
LINK_RATES_HZ: dict[str, dict[int, float]] = {
    "normal": {
        _M.MAVLINK_MSG_ID_ATTITUDE: 10.0, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 5.0,
        _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0, _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
        _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 1.0, _M.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 4.0, _M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        _M.MAVLINK_MSG_ID_ALTITUDE: 1.0, _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
        _M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0, _M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5, _M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, _M.MAVLINK_MSG_ID_VIBRATION: 0.1,
    },
    "onboard": {
        _M.MAVLINK_MSG_ID_ATTITUDE: 100.0, _M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
        _M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0, _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        _M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0, _M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
        _M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0, _M.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
        _M.MAVLINK_MSG_ID_VFR_HUD: 10.0, _M.MAVLINK_MSG_ID_ALTITUDE: 10.0,
        _M.MAVLINK_MSG_ID_SYS_STATUS: 5.0, _M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        _M.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0, _M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        _M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0, _M.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
        _M.MAVLINK_MSG_ID_HOME_POSITION: 0.5, _M.MAVLINK_MSG_ID_VIBRATION: 0.5,
    },
}
#: the QGroundControl link's rates (the first link's)
DEFAULT_RATES_HZ: dict[int, float] = LINK_RATES_HZ["normal"]



# --------------------------------------------------------------------------- counters
@dataclass(slots=True)
class GcsCounters:
    """Protocol-level counters (framing counters are each link's :class:`LinkCounters`)."""

    messages_in: int = 0
    messages_out: int = 0
    undecodable: int = 0  #: CRC-valid frames pymavlink could not decode
    unsigned_refused: int = 0  #: MAVLink 2 frames without a signature on a signed link
    mavlink1_refused: int = 0  #: MAVLink 1 frames on a signed link
    bad_signature: int = 0
    replayed: int = 0  #: signature timestamp not newer than the stream's last one
    stale_stream: int = 0  #: a new signed stream more than a minute behind our clock
    not_for_us: int = 0  #: addressed to another system/component, or our own echo
    handler_errors: int = 0  #: a handler raised: logged, the link goes on
    telemetry_errors: int = 0  #: a telemetry message that could not be packed (not sent)
    commands: int = 0
    commands_unsupported: int = 0
    commands_refused: int = 0
    params_set: int = 0
    params_refused: int = 0
    mission_uploads: int = 0
    mission_errors: int = 0
    manual_control_in: int = 0  #: MANUAL_CONTROL accepted (joystick, MAVSDK ManualControl)
    manual_control_lost: int = 0  #: sticks that stopped for MANUAL_CONTROL_LOSS_S

    def as_dict(self) -> dict[str, int]:
        return asdict(self)



class Link:
    """One ground-station link: its endpoint, mode, telemetry intervals and parameter queue."""

    def __init__(self, url: str, endpoint: MavEndpoint, index: int, mode: str) -> None:
        self.url = url
        self.ep = endpoint
        self.index = index
        self.mode = mode
        self.rates_hz = LINK_RATES_HZ[mode]
        self.intervals_s: dict[int, float] = {
            mid: (1.0 / hz if hz > 0 else -1.0) for mid, hz in self.rates_hz.items()}
        self.next_due_s: dict[int, float] = {}
        self.next_heartbeat_s = 0.0
        self.param_queue: collections.deque[int] = collections.deque()

    @property
    def codec(self) -> SigningCodec:
        codec: SigningCodec = self.ep.mav
        return codec


#: A message handler: (link it came on, message, wall-clock time in s).
Handler = Callable[[Link, MAVLinkMessage, float], None]


class LinkDispatch:
    """Links and dispatch: the state the protocol handlers share, sending, and the decoding and
    routing of incoming frames (``handlers``, filled by the server)."""

    vehicle: VehicleView
    commander: Commander
    params: ParamStore
    sysid: int
    compid: int
    counters: GcsCounters
    guard: InputGuard
    handlers: dict[int, Handler]
    _key: bytes | None
    _links: list[Link]

    # ------------------------------------------------------------------ sending
    def _send(self, link: Link, msg: MAVLinkMessage) -> None:
        link.ep.send(msg)
        self.counters.messages_out += 1

    def _broadcast(self, msg: MAVLinkMessage) -> None:
        for link in self._links:
            self._send(link, msg)

    def statustext(self, severity: Severity, text: str) -> None:
        """Send a STATUSTEXT (at most 50 characters are kept) on every link."""
        data = text.encode("ascii", "replace")[:50]
        self._broadcast(mavlink2.MAVLink_statustext_message(int(severity), data, 0, 0))

    # ------------------------------------------------------------------ receiving
    def _on_frame(self, link: Link, frame: RawFrame, now: float) -> None:
        c = self.counters
        codec = link.codec
        try:
            msg = link.ep.decode(frame)
        except mavlink2.MAVError as exc:
            if self._key is not None and "signature" in str(exc):
                raw = frame.frame
                if raw[0] == STX_V1:
                    c.mavlink1_refused += 1
                elif raw[2] & IFLAG_SIGNED:
                    name = codec.last_failure or "bad_signature"
                    setattr(c, name, getattr(c, name) + 1)
                else:
                    c.unsigned_refused += 1
            else:
                c.undecodable += 1
            codec.last_failure = ""
            return
        c.messages_in += 1
        if frame.sysid == self.sysid and frame.compid == self.compid:
            c.not_for_us += 1  # our own frames coming back (a loop in the network)
            return
        handler = self.handlers.get(frame.msg_id)
        if handler is None:
            return
        try:
            handler(link, msg, now)
        except BadField as exc:  # a field failed its check: the message is ignored
            self.guard.refuse(exc)
        except Exception:  # a malformed but CRC-valid message must not stop the vehicle
            c.handler_errors += 1
            log.exception("%s: error handling %s", link.url, msg.get_type())

    def _for_us(self, msg: MAVLinkMessage, mission: bool = False) -> bool:
        ts = int(getattr(msg, "target_system", 0))
        tc = int(getattr(msg, "target_component", 0))
        comps = (0, self.compid, mavlink2.MAV_COMP_ID_MISSIONPLANNER) if mission else (
            0, self.compid)
        if ts in (0, self.sysid) and tc in comps:
            return True
        self.counters.not_for_us += 1
        return False

