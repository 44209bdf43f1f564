"""The stand-in autopilot's ground-station side: what QGroundControl and MAVSDK talk to.

:class:`GcsServer` serves one or more ground-station links (transport URLs; PX4 SITL's
defaults are ``udpout://127.0.0.1:14550`` for QGroundControl and ``udpout://127.0.0.1:14540``
for APIs) as a PX4 vehicle would (PROTOCOL.md, "What a ground station needs from a vehicle"):

* identity: HEARTBEAT at 1 Hz from (sysid, compid 1), MAV_AUTOPILOT_PX4,
  MAV_TYPE_VTOL_FIXEDROTOR, base_mode (custom mode enabled, armed, PX4's auto/guided/stabilize
  flags), custom_mode = PX4 main << 16 | sub << 24; AUTOPILOT_VERSION on request.
* telemetry at per-link rates (SET_MESSAGE_INTERVAL on a link changes that link only, like
  PX4), scheduled on the WALL clock so a ground station is served the same whether the
  simulation runs in real time or faster.
* commands (COMMAND_LONG and COMMAND_INT) with a COMMAND_ACK each; unknown ones are answered
  MAV_RESULT_UNSUPPORTED at once.
* the PARAM protocol over a :class:`~hitl_bridge.mavlink.param_store.ParamStore` (int32 values
  encoded bytewise, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as PX4).
* the MISSION protocol (int items; float MISSION_ITEM/REQUEST answered too) for the mission;
  the geofence (polygon and circle inclusion/exclusion areas,
  :mod:`hitl_bridge.autopilot.commander.geofence`) is stored, downloadable and enforced by
  the commander (GF_ACTION on a breach); rally points (MAV_CMD_NAV_RALLY_POINT) are stored
  and Return goes to the nearest of them and home.
* MAVLink 2 signing when a key is configured: every incoming frame must carry a valid signature
  (unsigned, wrongly signed, MAVLink 1 and replayed frames are dropped and counted; no reply,
  as PX4 and ArduPilot do); outgoing frames are signed. The key is never logged.

Field checks (:mod:`hitl_bridge.mavlink.validate`, the server's ``guard``): every command's
parameters by :data:`COMMAND_RULES` (refused: MAV_RESULT_DENIED), PARAM_SET's type and value
(refused: the PARAM_VALUE of the unchanged value), mission items' params, x, y, z (refused:
MISSION_ACK MAV_MISSION_INVALID_PARAMn), MANUAL_CONTROL's axes (refused: ignored); each refusal
counted by message and field and logged, rate-limited. Telemetry fields saturate, so a state
driven far off by its inputs is still reported.

Threading: one thread owns the server (``poll`` and the vehicle/commander it reads); pymavlink
keeps per-link sequence numbers and signing timestamps without locks (PROTOCOL.md).

Known limits (see the module's tests for what is verified): no MAVLink FTP, no component
metadata, no RC_CHANNELS_OVERRIDE, no parameter-file caching (_HASH_CHECK).
MANUAL_CONTROL drives Position and Altitude modes (:meth:`Commander.manual_control`); sticks
silent for :data:`MANUAL_CONTROL_LOSS_S` of wall time switch either to Hold.

The server is split along those jobs, one module each: :mod:`.links` (the links and the
dispatch of incoming frames), :mod:`.telemetry` (HEARTBEAT and the streams),
:mod:`.commands`, :mod:`.parameters`, :mod:`.missions`, :mod:`.signing`, :mod:`.vehicle` (what
the ground station is shown) and :mod:`.server` (:class:`GcsServer`, which puts them together).
"""

from hitl_bridge.standin.gcs.commands import (
    COMMAND_RULES,
    MANUAL_CONTROL_LOSS_S,
    MIN_INTERVAL_S,
    Cmd,
    FailureCommand,
    FieldRule,
    check_command,
)
from hitl_bridge.standin.gcs.links import DEFAULT_RATES_HZ, LINK_RATES_HZ, GcsCounters, Link
from hitl_bridge.standin.gcs.missions import MISSION_RETRIES, MISSION_RETRY_S
from hitl_bridge.standin.gcs.parameters import PARAMS_PER_POLL, commander_params
from hitl_bridge.standin.gcs.server import MAX_READS_PER_POLL, GcsServer
from hitl_bridge.standin.gcs.signing import load_signing_key, signing_timestamp
from hitl_bridge.standin.gcs.telemetry import CAPABILITIES, PX4_FLIGHT_SW_VERSION
from hitl_bridge.standin.gcs.vehicle import VehicleView, ViewExtras, view_from_state

__all__ = [
    "CAPABILITIES", "COMMAND_RULES", "DEFAULT_RATES_HZ", "LINK_RATES_HZ", "MANUAL_CONTROL_LOSS_S",
    "MAX_READS_PER_POLL", "MIN_INTERVAL_S", "MISSION_RETRIES", "MISSION_RETRY_S",
    "PARAMS_PER_POLL", "PX4_FLIGHT_SW_VERSION", "Cmd", "FailureCommand", "FieldRule",
    "GcsCounters", "GcsServer", "Link", "VehicleView", "ViewExtras", "check_command",
    "commander_params", "load_signing_key", "signing_timestamp", "view_from_state",
]
