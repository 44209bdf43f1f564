"""The PARAM protocol over a :class:`~hitl_bridge.mavlink.param_store.ParamStore`.

int32 values are encoded bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, as PX4); a
list request streams at most :data:`PARAMS_PER_POLL` PARAM_VALUEs per link per poll. A refused
PARAM_SET (bad type or value: counted in the server's ``guard``; or refused by the store) is
answered with the PARAM_VALUE of the unchanged value. :func:`commander_params` exposes the
commander's settings under PX4's names.
"""

from __future__ import annotations

import collections
import logging
import struct

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import Commander, Severity
from hitl_bridge.mavlink.mav import MAVLinkMessage
from hitl_bridge.mavlink.param_store import ParamStore, ParamType
from hitl_bridge.mavlink.validate import BadField, finite, int_in
from hitl_bridge.standin.gcs.links import Link, LinkDispatch

log = logging.getLogger(__name__)

PARAMS_PER_POLL = 24  #: PARAM_VALUEs per link per poll while a list is streaming


def _encode_param(ptype: ParamType, value: float) -> float:
    if ptype == ParamType.INT32:  # bytewise: the int's bytes in the float field (PX4)
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)



_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _decode_param(wire_type: int, raw: float) -> float:
    fmt = _INT_FORMATS.get(wire_type)
    if fmt is None:
        return float(raw)
    buf = struct.pack("<f", raw)
    return float(struct.unpack_from(fmt, buf)[0])


class ParameterProtocol(LinkDispatch):
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET; the list streamed per link."""

    def _send_params(self, link: Link) -> None:
        """Send the next PARAM_VALUEs of ``link``'s list request (bounded per poll)."""
        n = len(self.params)
        for _ in range(min(PARAMS_PER_POLL, len(link.param_queue))):
            i = link.param_queue.popleft()
            if i < n:
                self._send(link, self._param_value(i))

    def _param_value(self, index: int) -> MAVLinkMessage:
        prm = self.params.param(index)
        value = _encode_param(prm.ptype, prm.getter())
        return mavlink2.MAVLink_param_value_message(prm.name.encode("ascii"), value,
                                                    int(prm.ptype), len(self.params), index)

    def _on_param_request_list(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if self._for_us(msg):
            link.param_queue = collections.deque(range(len(self.params)))

    @staticmethod
    def _param_name(msg: MAVLinkMessage) -> str:
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        return str(name).rstrip("\0")

    def _on_param_request_read(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        index = int(msg.param_index)
        if index < 0:
            name = self._param_name(msg)
            if name not in self.params:
                self.counters.params_refused += 1
                self.statustext(Severity.WARNING, f"unknown parameter {name}")
                return
            index = self.params.index_of(name)
        if index >= len(self.params):
            self.counters.params_refused += 1
            return
        self._send(link, self._param_value(index))

    def _on_param_set(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        name = self._param_name(msg)
        try:
            ptype = int_in("PARAM_SET", "param_type", msg.param_type, 1, 10)  # MAV_PARAM_TYPE
            value = finite("PARAM_SET", "param_value", _decode_param(ptype, msg.param_value))
        except BadField as exc:
            self.guard.refuse(exc)
            ok, why = False, f"{name}: {exc.field} {exc.why}"
        else:
            ok, why = self.params.set(name, value)
        if ok:
            self.counters.params_set += 1
            log.info("parameter %s = %g", name, value)
        else:
            self.counters.params_refused += 1
            self.statustext(Severity.WARNING, why)
            if name not in self.params:
                return  # no value to report back
        # the current value (new, or old after a refusal) goes to every link, like PX4
        self._broadcast(self._param_value(self.params.index_of(name)))



def commander_params(store: ParamStore, commander: Commander) -> None:
    """Expose the commander's settings under PX4's names (MAVSDK's ``set_takeoff_altitude``
    and ``set_return_to_launch_altitude`` write MIS_TAKEOFF_ALT and RTL_RETURN_ALT)."""
    for name, fld in (("MIS_TAKEOFF_ALT", "takeoff_alt_m"),
                      ("RTL_RETURN_ALT", "rtl_return_alt_m"),
                      ("NAV_ACC_RAD", "acceptance_radius_fw_m"),
                      ("NAV_MC_ALT_RAD", "alt_acceptance_mc_m"),
                      ("NAV_FW_ALT_RAD", "alt_acceptance_fw_m"),
                      ("NAV_LOITER_RAD", "loiter_radius_fw_m"),
                      ("COM_DISARM_LAND", "disarm_after_land_s"),
                      ("COM_DISARM_PRFLT", "disarm_preflight_s"),
                      ("MPC_VEL_MANUAL", "manual_max_speed_m_s"),
                      # the guidance's MPC_Z_VEL_MAX_UP/DN bound these too
                      ("SI_MAN_Z_VEL_UP", "manual_max_climb_m_s"),
                      ("SI_MAN_Z_VEL_DN", "manual_max_descent_m_s"),
                      ("MPC_MAN_Y_MAX", "manual_max_yaw_rate_deg_s"),
                      ("MAN_DEADZONE", "manual_deadzone"),
                      ("MPC_MAN_TILT_MAX", "manual_max_tilt_deg"),
                      ("FW_MAN_R_MAX", "fw_manual_roll_max_deg"),
                      ("GF_ACTION", "fence_action"),
                      ("GF_MAX_HOR_DIST", "fence_max_hor_dist_m"),
                      ("GF_MAX_VER_DIST", "fence_max_ver_dist_m"),
                      ("BAT_LOW_THR", "bat_low_thr"),
                      ("BAT_CRIT_THR", "bat_crit_thr"),
                      ("BAT_EMERGEN_THR", "bat_emergency_thr"),
                      ("COM_LOW_BAT_ACT", "low_bat_action")):
        store.add_field(name, commander, "p", fld)

