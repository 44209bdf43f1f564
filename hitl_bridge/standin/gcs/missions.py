"""The MISSION protocol: up- and download and clearing of the mission, geofence and rally points.

Int items (MISSION_ITEM_INT / MISSION_REQUEST_INT), the float ones answered too. The mission
goes to the commander; the geofence (polygon and circle inclusion/exclusion areas,
:mod:`hitl_bridge.autopilot.commander.geofence`) is stored, downloadable and enforced by the
commander (GF_ACTION on a breach); rally points (MAV_CMD_NAV_RALLY_POINT) are stored and Return
goes to the nearest of them and home. One upload at a time; an item not answered within
:data:`MISSION_RETRY_S` is asked again, :data:`MISSION_RETRIES` times. A field that fails its
check refuses the item with MISSION_ACK MAV_MISSION_INVALID_PARAMn.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import MissionItem, MissionItemError, Severity
from hitl_bridge.autopilot.commander.geofence import (
    FENCE_COMMANDS,
    FenceError,
    FenceItem,
    fence_from_items,
)
from hitl_bridge.mavlink.mav import MAVLinkMessage
from hitl_bridge.mavlink.validate import BadField, finite, finite_or_nan
from hitl_bridge.standin.gcs.links import Link
from hitl_bridge.standin.gcs.telemetry import INT32_MAX, TelemetryStreams

log = logging.getLogger(__name__)

MISSION_RETRY_S = 1.0  #: re-request a mission item after this long without an answer
MISSION_RETRIES = 5
_RALLY_POINT = 5100  # MAV_CMD_NAV_RALLY_POINT
_FENCE_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
                           mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})


#: the MAV_MISSION_RESULT of a mission item field that failed its check
_MISSION_PARAM_ERRORS = {
    "param1": MissionItemError.INVALID_PARAM1, "param2": MissionItemError.INVALID_PARAM2,
    "param3": MissionItemError.INVALID_PARAM3, "param4": MissionItemError.INVALID_PARAM4,
    "x": MissionItemError.INVALID_PARAM5_X, "y": MissionItemError.INVALID_PARAM6_Y,
    "z": MissionItemError.INVALID_PARAM7}



@dataclass(slots=True)
class _Upload:
    link: Link
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem]
    last_s: float
    retries: int = 0


class MissionProtocol(TelemetryStreams):
    """MISSION_COUNT/ITEM/REQUEST/CLEAR_ALL/SET_CURRENT for missions, fences and rally points."""

    _upload: _Upload | None
    _fence: list[MissionItem]
    _rally: list[MissionItem]

    def _mission_ack(self, link: Link, msg: MAVLinkMessage, result: int,
                     mission_type: int) -> None:
        if result != mavlink2.MAV_MISSION_ACCEPTED:
            self.counters.mission_errors += 1
        self._send(link, mavlink2.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, mission_type))

    def _stored(self, mission_type: int) -> list[MissionItem] | None:
        if mission_type == mavlink2.MAV_MISSION_TYPE_MISSION:
            return self.commander.mission
        if mission_type == mavlink2.MAV_MISSION_TYPE_FENCE:
            return self._fence
        if mission_type == mavlink2.MAV_MISSION_TYPE_RALLY:
            return self._rally
        return None

    def _request_item(self, up: _Upload, seq: int) -> None:
        self._send(up.link, mavlink2.MAVLink_mission_request_int_message(
            up.partner[0], up.partner[1], seq, up.mission_type))

    def _on_mission_count(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and (self._upload.partner != partner
                                         or self._upload.link is not link):
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_DENIED, mtype)
            return
        self._upload = None
        count = int(msg.count)
        if self._stored(mtype) is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        if count > self.commander.p.max_mission_items:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_NO_SPACE, mtype)
            return
        if count == 0:
            if mtype == mavlink2.MAV_MISSION_TYPE_MISSION:
                self.commander.set_mission([])
            elif mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
                self._set_fence([])
            elif mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
                self._set_rally([])
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        self._upload = _Upload(link, partner, mtype, count, [], now)
        self._request_item(self._upload, 0)

    def _on_mission_item(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        up = self._upload
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if up is None or up.partner != partner or up.link is not link:
            return  # a late duplicate after the upload ended
        mtype = int(getattr(msg, "mission_type", 0))
        seq = int(msg.seq)
        if mtype != up.mission_type or seq != len(up.items):
            self._request_item(up, len(up.items))  # out of order: ask again for ours
            up.last_s = now
            return
        err: MissionItemError | None = None
        try:
            item = self._item_from_msg(msg)
        except BadField as exc:
            self.guard.refuse(exc)
            item = None
            err = _MISSION_PARAM_ERRORS[exc.field]
        if err is not None:
            pass  # a field failed its check
        elif item is None:
            err = MissionItemError.UNSUPPORTED_FRAME
        elif mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
            err = (None if item.command in FENCE_COMMANDS else MissionItemError.UNSUPPORTED)
            if err is None and item.frame not in _FENCE_FRAMES:
                err = MissionItemError.UNSUPPORTED_FRAME
        elif mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
            err = (None if item.command == _RALLY_POINT else MissionItemError.UNSUPPORTED)
            if err is None and item.frame not in _FENCE_FRAMES:
                err = MissionItemError.UNSUPPORTED_FRAME
            if err is None and not (-900_000_000 <= item.x <= 900_000_000
                                    and -1_800_000_000 <= item.y <= 1_800_000_000):
                err = MissionItemError.INVALID_PARAM5_X
        else:
            err = self.commander.validate_item(item)
        if err is not None or item is None:
            self._upload = None
            self._mission_ack(link, msg, int(err or MissionItemError.UNSUPPORTED), mtype)
            why = err.name if err is not None else "?"
            self.statustext(Severity.WARNING, f"Mission item {seq} refused ({why})")
            return
        up.items.append(item)
        up.last_s = now
        up.retries = 0
        if len(up.items) < up.count:
            self._request_item(up, len(up.items))
            return
        self._upload = None
        if mtype == mavlink2.MAV_MISSION_TYPE_RALLY:
            self._set_rally(up.items)
            self.counters.mission_uploads += 1
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        if mtype == mavlink2.MAV_MISSION_TYPE_FENCE:
            try:
                self._set_fence(up.items)
            except FenceError as exc:
                self._mission_ack(link, msg, mavlink2.MAV_MISSION_INVALID_PARAM1
                                  if exc.bad_param1 else mavlink2.MAV_MISSION_UNSUPPORTED,
                                  mtype)
                self.statustext(Severity.WARNING, f"Geofence refused: item {exc.seq}")
                log.warning("geofence upload refused: %s", exc)
                return
            self.counters.mission_uploads += 1
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)
            return
        err2 = self.commander.set_mission(up.items)
        if err2 is not None:
            self._mission_ack(link, msg, int(err2), mtype)
            return
        self.counters.mission_uploads += 1
        self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)

    def _set_rally(self, items: list[MissionItem]) -> None:
        """Store the rally points; the commander returns to the nearest of them and home."""
        origin = self.commander.origin
        self._rally = list(items)
        self.commander.set_rally([
            np.asarray(origin.to_ned(it.x * 1e-7, it.y * 1e-7, origin.alt_m), dtype=float)
            for it in items])

    def _set_fence(self, items: list[MissionItem]) -> None:
        """Store and apply a fence (raises FenceError, keeping the old one, if it is bad)."""
        origin = self.commander.origin

        def to_ne(lat_deg: float, lon_deg: float) -> tuple[float, float]:
            n, e, _ = origin.to_ned(lat_deg, lon_deg, origin.alt_m)
            return float(n), float(e)

        fence = fence_from_items([FenceItem(it.command, it.param1, it.x, it.y)
                                  for it in items], to_ne)
        self._fence = list(items)
        self.commander.set_fence(fence)
        if items:
            self.statustext(Severity.INFO, f"Geofence: {len(fence.areas)} area(s)")

    @staticmethod
    def _item_from_msg(msg: MAVLinkMessage) -> MissionItem | None:
        """The item (None: a float message whose x, y do not fit its frame's int32); raises
        BadField for an infinite param1..4 (NaN: not set), a non-finite x, y or z."""
        name = msg.get_type()
        for i in range(1, 5):
            finite_or_nan(name, f"param{i}", getattr(msg, f"param{i}"))
        finite(name, "z", msg.z)
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_ITEM:
            finite(name, "x", msg.x)
            finite(name, "y", msg.y)
        frame = int(msg.frame)
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_ITEM:
            if not (math.isfinite(msg.x) and math.isfinite(msg.y)):
                return None
            global_frame = frame in (mavlink2.MAV_FRAME_GLOBAL,
                                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT)
            scale = 1e7 if global_frame else 1.0
            if abs(msg.x * scale) > INT32_MAX or abs(msg.y * scale) > INT32_MAX:
                return None
            x, y = round(msg.x * scale), round(msg.y * scale)
            # the float message names its global frames without _INT; store the int ones
            frame = {mavlink2.MAV_FRAME_GLOBAL: mavlink2.MAV_FRAME_GLOBAL_INT,
                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT:
                         mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}.get(frame, frame)
        else:
            x, y = int(msg.x), int(msg.y)
        return MissionItem(command=int(msg.command), frame=frame, param1=float(msg.param1),
                           param2=float(msg.param2), param3=float(msg.param3),
                           param4=float(msg.param4), x=x, y=y, z=float(msg.z),
                           autocontinue=bool(msg.autocontinue))

    def _check_upload(self, now: float) -> None:
        up = self._upload
        if up is None or now - up.last_s < MISSION_RETRY_S:
            return
        if up.retries >= MISSION_RETRIES:
            log.warning("%s: mission upload timed out at item %d", up.link.url, len(up.items))
            self._upload = None
            self.counters.mission_errors += 1
            self._send(up.link, mavlink2.MAVLink_mission_ack_message(
                up.partner[0], up.partner[1], mavlink2.MAV_MISSION_OPERATION_CANCELLED,
                up.mission_type))
            return
        up.retries += 1
        up.last_s = now
        self._request_item(up, len(up.items))

    def _on_mission_request_list(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        items = self._stored(mtype)
        if items is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._send(link, mavlink2.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), len(items), mtype))

    def _on_mission_request(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        items = self._stored(mtype)
        seq = int(msg.seq)
        if items is None or not 0 <= seq < len(items):
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        it = items[seq]
        current = int(seq == self.commander.mission_index)
        dst = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_msgId() == mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_INT:
            out = mavlink2.MAVLink_mission_item_int_message(
                dst[0], dst[1], seq, it.frame, it.command, current, int(it.autocontinue),
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)
        else:
            frame = {mavlink2.MAV_FRAME_GLOBAL_INT: mavlink2.MAV_FRAME_GLOBAL,
                     mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
                         mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(it.frame, it.frame)
            scale = 1e-7 if frame in (mavlink2.MAV_FRAME_GLOBAL,
                                      mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT) else 1.0
            out = mavlink2.MAVLink_mission_item_message(
                dst[0], dst[1], seq, frame, it.command, current, int(it.autocontinue),
                it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z,
                mtype)
        self._send(link, out)

    def _on_mission_clear_all(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype in (mavlink2.MAV_MISSION_TYPE_MISSION, mavlink2.MAV_MISSION_TYPE_ALL):
            self.commander.set_mission([])
        if mtype in (mavlink2.MAV_MISSION_TYPE_FENCE, mavlink2.MAV_MISSION_TYPE_ALL):
            self._set_fence([])
        if mtype in (mavlink2.MAV_MISSION_TYPE_RALLY, mavlink2.MAV_MISSION_TYPE_ALL):
            self._set_rally([])
        if mtype != mavlink2.MAV_MISSION_TYPE_ALL and self._stored(mtype) is None:
            self._mission_ack(link, msg, mavlink2.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._mission_ack(link, msg, mavlink2.MAV_MISSION_ACCEPTED, mtype)

    def _on_mission_set_current(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg, mission=True):
            return
        ok, why = self.commander.set_mission_current(int(msg.seq))
        if not ok:
            self.statustext(Severity.WARNING, why)
        self._send(link, self._mission_current())

