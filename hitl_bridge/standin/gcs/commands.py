"""Command handling: COMMAND_LONG, COMMAND_INT, SET_MODE and MANUAL_CONTROL.

Every command gets a COMMAND_ACK; one not in :data:`COMMAND_RULES` is answered
MAV_RESULT_UNSUPPORTED at once, one whose parameter fails its check MAV_RESULT_DENIED (counted
in the server's ``guard``). MANUAL_CONTROL drives Position and Altitude modes
(:meth:`Commander.manual_control`); sticks silent for :data:`MANUAL_CONTROL_LOSS_S` of wall
time switch either to Hold.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink2

from hitl_bridge.autopilot.commander.commander import FlightMode, Severity
from hitl_bridge.autopilot.guidance import VtolState
from hitl_bridge.mavlink.mav import MAVLinkMessage
from hitl_bridge.mavlink.validate import BadField, finite, finite_or_nan, in_range, int_in
from hitl_bridge.standin.gcs.links import Link
from hitl_bridge.standin.gcs.telemetry import INT32_MAX, TelemetryStreams

log = logging.getLogger(__name__)

#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces (PX4: skips the checks)
_FORCE_MAGIC = 21196
MIN_INTERVAL_S = 0.004  #: fastest telemetry rate accepted (250 Hz)

#: modes in which PX4 answers a transition to FW with TEMPORARILY_REJECTED (vtol_att_control:
#: take-off, land, return; the stand-in has no orbit mode)
_NO_FW_TRANSITION_MODES = (FlightMode.TAKEOFF, FlightMode.LAND, FlightMode.RTL)


@dataclass(slots=True)
class Cmd:
    """A command normalised from COMMAND_LONG or COMMAND_INT."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int  #: COMMAND_INT's frame; COMMAND_LONG: MAV_FRAME_GLOBAL (PX4's reading)
    x: int  #: COMMAND_INT x (degE7 in global frames)
    y: int


#: MANUAL_CONTROL timeout on the wall clock (PX4's COM_RC_LOSS_T default): the sticks come
#: from a person at wall-clock rate whatever the simulation's speed
MANUAL_CONTROL_LOSS_S = 0.5
_AXIS_UNUSED = 32767  # INT16_MAX: the axis is not used (common.xml)
_INJECT_FAILURE = 420  # MAV_CMD_INJECT_FAILURE


class FailureCommand(Protocol):
    """What answers MAV_CMD_INJECT_FAILURE
    (:class:`hitl_bridge.standin.failure_injection.FailureInjection`)."""

    def command(self, param1: float, param2: float, param3: float) -> tuple[int, str]:
        """The MAV_RESULT and the STATUSTEXT ("" for none) of failure unit ``param1``, type
        ``param2``, instance ``param3``."""
        ...


def _message_id(message: str, field: str, value: float) -> float:
    return int_in(message, field, value, 0, 2**24 - 1)  # MAVLink 2 ids are 24 bits


def _interval_us(message: str, field: str, value: float) -> float:
    # -1 stops, 0 is the default rate; MESSAGE_INTERVAL reports the interval as an int32
    return in_range(message, field, value, -1.0, 2**31 - 1)


#: A field check: (message name, field name, value) -> the value, or raises BadField.
FieldRule = Callable[[str, str, float], float]
_F: FieldRule = finite
_N: FieldRule = finite_or_nan  # NaN = not set (common.xml)

#: The commands the server runs, with the check of each of the 7 parameters it reads (None:
#: not read). A command not listed is answered MAV_RESULT_UNSUPPORTED; one whose parameter
#: fails is answered MAV_RESULT_DENIED (counted in ``guard``). COMMAND_INT's param5/6 are its
#: integer x, y.
COMMAND_RULES: dict[int, tuple[FieldRule | None, ...]] = {
    mavlink2.MAV_CMD_COMPONENT_ARM_DISARM: (_F, _N, None, None, None, None, None),
    mavlink2.MAV_CMD_NAV_TAKEOFF: (None, None, None, None, None, None, _N),
    mavlink2.MAV_CMD_DO_VTOL_TRANSITION: (_F, None, None, None, None, None, None),
    mavlink2.MAV_CMD_NAV_LAND: (None,) * 7,
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: (None,) * 7,
    mavlink2.MAV_CMD_DO_SET_MODE: (_F, _F, _F, None, None, None, None),
    mavlink2.MAV_CMD_DO_REPOSITION: (None, None, None, _N, _N, _N, _N),
    mavlink2.MAV_CMD_MISSION_START: (None,) * 7,
    mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT: (_F, None, None, None, None, None, None),
    mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL: (_message_id, _interval_us, None, None, None, None,
                                            None),
    mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL: (_message_id, None, None, None, None, None, None),
    mavlink2.MAV_CMD_REQUEST_MESSAGE: (_message_id, None, None, None, None, None, None),
    mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (None,) * 7,
    # failure unit, failure type, instance (hitl_bridge.standin.failure_injection)
    _INJECT_FAILURE: (_F, _F, _F, None, None, None, None),
}


def check_command(cmd: Cmd) -> None:
    """Raise BadField for the first parameter of ``cmd`` that fails its :data:`COMMAND_RULES`
    check (unknown commands pass: they are answered unsupported)."""
    rules = COMMAND_RULES.get(cmd.command)
    if rules is None:
        return
    kind = "COMMAND_INT" if cmd.is_int else "COMMAND_LONG"
    entry = mavlink2.enums["MAV_CMD"].get(cmd.command)
    message = f"{kind}({entry.name if entry is not None else cmd.command})"
    names = ("param1", "param2", "param3", "param4") + (
        ("x", "y", "z") if cmd.is_int else ("param5", "param6", "param7"))
    for rule, name, value in zip(rules, names, cmd.params, strict=True):
        if rule is not None:
            rule(message, name, value)


class CommandHandling(TelemetryStreams):
    """Commands and sticks onto the commander's methods, each command ACKed."""

    #: MAV_CMD_INJECT_FAILURE's handler (:mod:`hitl_bridge.standin.failure_injection`), set by
    #: the owner of the plant; None: the command is UNSUPPORTED
    failure_injection: FailureCommand | None
    _manual_last_s: float | None

    # ------------------------------------------------------------------ commands
    def _on_command_long(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        cmd = Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      msg.param5, msg.param6, msg.param7), False,
                   mavlink2.MAV_FRAME_GLOBAL, 0, 0)
        self._command(link, msg, cmd)

    def _on_command_int(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if not self._for_us(msg):
            return
        cmd = Cmd(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                      float(msg.x), float(msg.y), msg.z), True, int(msg.frame),
                   int(msg.x), int(msg.y))
        self._command(link, msg, cmd)

    def _on_set_mode(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        if int(msg.target_system) != self.sysid:
            self.counters.not_for_us += 1
            return
        cmd = Cmd(mavlink2.MAV_CMD_DO_SET_MODE,
                   (float(msg.base_mode), float((msg.custom_mode >> 16) & 0xFF),
                    float((msg.custom_mode >> 24) & 0xFF), 0.0, 0.0, 0.0, 0.0), False,
                   mavlink2.MAV_FRAME_GLOBAL, 0, 0)
        self._command(link, msg, cmd)

    def _on_manual_control(self, link: Link, msg: MAVLinkMessage, now: float) -> None:
        """Sticks, scaled as PX4's mavlink receiver does (x, y, r / 1000; z / 1000 in 0..1,
        0.5 centre). An axis at INT16_MAX is "not used": centred; one outside -1000..1000
        refuses the message (BadField)."""
        if int(msg.target) not in (0, self.sysid):
            self.counters.not_for_us += 1
            return

        def axis(name: str, v: int, centre: float = 0.0) -> float:
            if v == _AXIS_UNUSED:
                return centre
            return in_range("MANUAL_CONTROL", name, v, -1000, 1000) / 1000.0

        sticks = (axis("x", msg.x), axis("y", msg.y), axis("z", msg.z, 0.5), axis("r", msg.r))

        self.counters.manual_control_in += 1
        self._manual_last_s = now
        self.commander.manual_control(*sticks)

    def _check_manual_control(self, now: float) -> None:
        last = self._manual_last_s
        if last is not None and now - last > MANUAL_CONTROL_LOSS_S:
            self._manual_last_s = None
            self.counters.manual_control_lost += 1
            log.warning("manual control lost (no MANUAL_CONTROL for %.1f s)",
                        MANUAL_CONTROL_LOSS_S)
            self.commander.manual_control_lost()

    def _command(self, link: Link, msg: MAVLinkMessage, cmd: Cmd) -> None:
        c = self.counters
        c.commands += 1
        after: list[MAVLinkMessage] = []
        try:
            check_command(cmd)
        except BadField as exc:
            self.guard.refuse(exc)
            result, reason = mavlink2.MAV_RESULT_DENIED, ""
        else:
            result, reason = self._run_command(link, cmd, after)
        if result == mavlink2.MAV_RESULT_UNSUPPORTED:
            c.commands_unsupported += 1
        elif result != mavlink2.MAV_RESULT_ACCEPTED:
            c.commands_refused += 1
        self._send(link, mavlink2.MAVLink_command_ack_message(
            cmd.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for extra in after:
            self._send(link, extra)
        if reason and cmd.command != mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            self.statustext(Severity.WARNING, reason)  # the commander reports arming itself

    def _run_command(self, link: Link, cmd: Cmd, after: list[MAVLinkMessage]
                     ) -> tuple[int, str]:
        p = cmd.params
        cm = self.commander
        ok_res = mavlink2.MAV_RESULT_ACCEPTED
        denied = mavlink2.MAV_RESULT_DENIED
        k = cmd.command
        if k not in COMMAND_RULES:
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        if k == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            force = int(p[1]) == _FORCE_MAGIC if math.isfinite(p[1]) else False
            if p[0] == 1.0:
                ok, why = cm.arm(force)
                return (ok_res, "") if ok else (mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, why)
            if p[0] == 0.0:
                ok, why = cm.disarm(force)
                return (ok_res, "") if ok else (denied, why)
            return denied, "Arm/disarm: param1 must be 0 or 1"
        if k == mavlink2.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            rel: float | None = None
            if math.isfinite(alt):
                rel = alt if self._relative_frame(cmd) else alt - cm.home_geo[2]
            return self._ok(cm.takeoff(rel))
        if k == mavlink2.MAV_CMD_DO_VTOL_TRANSITION:
            if p[0] not in (float(VtolState.MC), float(VtolState.FW)):
                return denied, "Transition: param1 must be 3 (MC) or 4 (FW)"
            target = VtolState(int(p[0]))
            if not (cm.armed and cm.in_air):
                # PX4's vtol_att_control accepts it and its preflight check then complains
                self.statustext(Severity.CRITICAL, "Transition ignored: vehicle on the ground")
                return ok_res, ""
            if target == VtolState.FW and cm.mode in _NO_FW_TRANSITION_MODES:
                # PX4 (vtol_att_control): not now, retry later; no text
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, ""
            return self._ok(cm.transition(target))
        if k == mavlink2.MAV_CMD_NAV_LAND:
            return self._ok(cm.land())
        if k == mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._ok(cm.rtl())
        if k == mavlink2.MAV_CMD_DO_SET_MODE:
            custom = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            if not math.isfinite(p[0]) or not int(p[0]) & custom:
                return denied, "Only PX4 custom modes are supported"
            main = int(p[1]) if math.isfinite(p[1]) else -1
            sub = int(p[2]) if math.isfinite(p[2]) else -1
            mode = FlightMode.from_px4(main, sub)
            if mode is None:
                return denied, f"Mode {main}/{sub} not supported"
            return self._ok(cm.set_mode(mode))
        if k == mavlink2.MAV_CMD_DO_REPOSITION:
            return self._reposition(cmd)
        if k == mavlink2.MAV_CMD_MISSION_START:
            return self._ok(cm.start_mission())
        if k == mavlink2.MAV_CMD_DO_SET_MISSION_CURRENT:
            if not math.isfinite(p[0]):
                return denied, "Mission item out of range"
            return self._ok(cm.set_mission_current(int(p[0])))
        if k == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, p[0], p[1])
        if k == mavlink2.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid not in link.intervals_s:
                return mavlink2.MAV_RESULT_UNSUPPORTED, ""
            iv = link.intervals_s[mid]
            after.append(mavlink2.MAVLink_message_interval_message(
                mid, int(round(iv * 1e6)) if iv > 0 else -1))
            return ok_res, ""
        if k in (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            mid = mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            if k == mavlink2.MAV_CMD_REQUEST_MESSAGE:
                mid = int(p[0]) if math.isfinite(p[0]) else -1
            builder = self._builders.get(mid)
            if builder is None:
                return mavlink2.MAV_RESULT_UNSUPPORTED, ""
            out = builder()
            if out is None:
                return mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, ""
            after.append(out)
            return ok_res, ""
        if k == _INJECT_FAILURE:
            return self._inject_failure(p)
        return mavlink2.MAV_RESULT_UNSUPPORTED, ""

    # ------------------------------------------------------------------ failure injection
    def _inject_failure(self, p: tuple[float, ...]) -> tuple[int, str]:
        """MAV_CMD_INJECT_FAILURE: the plant's failure injection decides (DENIED unless
        SYS_FAILURE_EN is 1, as PX4)."""
        fi = self.failure_injection
        if fi is None:
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        result, text = fi.command(float(p[0]), float(p[1]), float(p[2]))
        return int(result), text

    @staticmethod
    def _ok(outcome: tuple[bool, str]) -> tuple[int, str]:
        ok, why = outcome
        return (mavlink2.MAV_RESULT_ACCEPTED, "") if ok else (mavlink2.MAV_RESULT_DENIED, why)

    @staticmethod
    def _relative_frame(cmd: Cmd) -> bool:
        return cmd.is_int and cmd.frame in (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                            mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

    def _reposition(self, cmd: Cmd) -> tuple[int, str]:
        cm = self.commander
        p = cmd.params
        if cmd.is_int and cmd.frame not in (
                mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
                mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return mavlink2.MAV_RESULT_UNSUPPORTED, "Reposition: unsupported frame"
        if cmd.is_int:
            unset = (cmd.x == 0 and cmd.y == 0) or INT32_MAX in (cmd.x, cmd.y)
            lat, lon = (math.nan, math.nan) if unset else (cmd.x * 1e-7, cmd.y * 1e-7)
        else:
            lat, lon = p[4], p[5]
        alt = p[6]
        here = cm.pos_ned_m
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return mavlink2.MAV_RESULT_DENIED, "Reposition: invalid position"
            target = cm.origin.to_ned(lat, lon, cm.origin.alt_m)
        else:
            target = here.copy()
        if math.isfinite(alt):
            if self._relative_frame(cmd):
                target[2] = float(cm.home_ned_m[2]) - alt
            else:
                target[2] = cm.origin.alt_m - alt
        else:
            target[2] = here[2]
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else None
        return self._ok(cm.reposition(target, yaw))

    def _set_interval(self, link: Link, mid_f: float, interval_us: float) -> tuple[int, str]:
        mid = int(mid_f) if math.isfinite(mid_f) else -1
        if mid == mavlink2.MAVLINK_MSG_ID_HEARTBEAT:
            return mavlink2.MAV_RESULT_DENIED, "HEARTBEAT stays at 1 Hz"
        if mid not in self._builders or mid == mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION \
                or not math.isfinite(interval_us):
            return mavlink2.MAV_RESULT_UNSUPPORTED, ""
        if interval_us == 0:  # the link's default rate
            hz = link.rates_hz.get(mid, 0.0)
            link.intervals_s[mid] = 1.0 / hz if hz > 0 else -1.0
        elif interval_us < 0:
            link.intervals_s[mid] = -1.0
        else:
            link.intervals_s[mid] = max(interval_us * 1e-6, MIN_INTERVAL_S)
        link.next_due_s.pop(mid, None)
        return mavlink2.MAV_RESULT_ACCEPTED, ""

