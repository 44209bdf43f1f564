"""The commander's vocabulary: modes, the MAVLink enums it shares, origin, mission items, settings.

The numbers it shares with MAVLink (PX4 custom modes, MAV_CMD, MAV_FRAME, MAV_LANDED_STATE,
MAV_MISSION_RESULT, MAV_SEVERITY) are spelled as enums here with the protocol's values.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hitl_bridge.core.config import Invalid, num
from hitl_bridge.core.geodesy import geodetic_to_ned as _geodetic_to_ned
from hitl_bridge.core.geodesy import ned_to_geodetic as _ned_to_geodetic

F64 = NDArray[np.float64]

# --------------------------------------------------------------------------- protocol enums
class FlightMode(enum.Enum):
    """Stand-in modes with their PX4 custom mode (main, sub) from PX4's px4_custom_mode.h."""

    MANUAL = (1, 0)  # PX4_CUSTOM_MAIN_MODE_MANUAL: not supported (unassisted sticks)
    ALTCTL = (2, 0)  # PX4_CUSTOM_MAIN_MODE_ALTCTL
    POSCTL = (3, 0)  # PX4_CUSTOM_MAIN_MODE_POSCTL, PX4_CUSTOM_SUB_MODE_POSCTL_POSCTL
    HOLD = (4, 3)  # AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LOITER
    TAKEOFF = (4, 2)  # AUTO, PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
    MISSION = (4, 4)  # AUTO, PX4_CUSTOM_SUB_MODE_AUTO_MISSION
    RTL = (4, 5)  # AUTO, PX4_CUSTOM_SUB_MODE_AUTO_RTL
    LAND = (4, 6)  # AUTO, PX4_CUSTOM_SUB_MODE_AUTO_LAND

    @property
    def px4_main(self) -> int:
        return int(self.value[0])

    @property
    def px4_sub(self) -> int:
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode as PX4 packs it: main << 16 | sub << 24."""
        return (self.px4_main << 16) | (self.px4_sub << 24)

    @classmethod
    def from_px4(cls, main: int, sub: int) -> FlightMode | None:
        """The mode of a PX4 (main, sub) pair, or None if the stand-in has no such mode.

        PX4 accepts POSCTL with sub 0 only; AUTO needs a sub mode.
        """
        for mode in cls:
            if mode.value == (main, sub):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        return cls.from_px4((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


class BatteryLevel(enum.IntEnum):
    """The battery failsafe's levels (PX4's battery_status warning)."""

    OK = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Severity(enum.IntEnum):
    """MAV_SEVERITY (STATUSTEXT)."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class MavCmd(enum.IntEnum):
    """The MAV_CMD values of the mission items the commander executes."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_VTOL_TAKEOFF = 84
    NAV_VTOL_LAND = 85
    DO_CHANGE_SPEED = 178
    DO_DIGICAM_CONTROL = 203
    DO_SET_CAM_TRIGG_DIST = 206
    SET_CAMERA_MODE = 530
    IMAGE_START_CAPTURE = 2000
    IMAGE_STOP_CAPTURE = 2001
    DO_VTOL_TRANSITION = 3000


class MavFrame(enum.IntEnum):
    """MAV_FRAME values a mission item may use."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


class MissionItemError(enum.IntEnum):
    """Why an item is refused; the values are MAV_MISSION_RESULT's."""

    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12


NAV_COMMANDS = frozenset({MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_UNLIM, MavCmd.NAV_LOITER_TIME,
                           MavCmd.NAV_LAND, MavCmd.NAV_TAKEOFF, MavCmd.NAV_VTOL_TAKEOFF,
                           MavCmd.NAV_VTOL_LAND})
NO_OP_COMMANDS = frozenset({MavCmd.DO_DIGICAM_CONTROL, MavCmd.DO_SET_CAM_TRIGG_DIST,
                             MavCmd.SET_CAMERA_MODE, MavCmd.IMAGE_START_CAPTURE,
                             MavCmd.IMAGE_STOP_CAPTURE})
SUPPORTED_COMMANDS = frozenset(int(c) for c in MavCmd)
GLOBAL_FRAMES = frozenset({MavFrame.GLOBAL, MavFrame.GLOBAL_INT, MavFrame.GLOBAL_RELATIVE_ALT,
                            MavFrame.GLOBAL_RELATIVE_ALT_INT})
RELATIVE_FRAMES = frozenset({MavFrame.GLOBAL_RELATIVE_ALT, MavFrame.GLOBAL_RELATIVE_ALT_INT})
ARMABLE_MODES = frozenset({FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.HOLD,
                            FlightMode.TAKEOFF, FlightMode.MISSION})
#: the modes the sticks fly
STICK_MODES = frozenset({FlightMode.POSCTL, FlightMode.ALTCTL})


# --------------------------------------------------------------------------- data
@dataclass(frozen=True, slots=True)
class GeoPoint:
    """A WGS-84 point: latitude/longitude in degrees, ellipsoidal height in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> F64:
        """(3,) NED metres of a geodetic point in the frame at this origin."""
        return np.array(_geodetic_to_ned(lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg,
                                         self.alt_m))

    def from_ned(self, pos_ned_m: F64) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt m) of a (3,) NED position in the frame at this origin."""
        return _ned_to_geodetic(float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]),
                                self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item as MISSION_ITEM_INT carries it (``x``/``y`` are degE7 in global
    frames; ``z`` is metres, relative to home in the relative-altitude frames)."""

    command: int
    frame: int = MavFrame.GLOBAL_RELATIVE_ALT_INT
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: bool = True


@dataclass(frozen=True, kw_only=True)
class CommanderParams:
    """Mode-logic settings (PX4's names in comments: the GCS exposes them under those)."""

    takeoff_alt_m: float = num(10.0, gt=0)  # MIS_TAKEOFF_ALT
    acceptance_radius_mc_m: float = num(2.0, gt=0)
    acceptance_radius_fw_m: float = num(40.0, gt=0)  # NAV_ACC_RAD
    alt_acceptance_mc_m: float = num(1.0, gt=0)  # NAV_MC_ALT_RAD
    alt_acceptance_fw_m: float = num(10.0, gt=0)  # NAV_FW_ALT_RAD
    loiter_radius_fw_m: float = num(80.0, gt=0)  # NAV_LOITER_RAD
    rtl_return_alt_m: float = num(30.0, gt=0)  # RTL_RETURN_ALT
    #: a FW vehicle landing somewhere starts its back transition this far from the point
    back_transition_dist_m: float = num(150.0, gt=0)
    land_detect_time_s: float = num(1.0, gt=0)
    land_max_horizontal_speed_m_s: float = num(0.5, gt=0)
    land_max_vertical_speed_m_s: float = num(0.3, gt=0)
    disarm_after_land_s: float = num(2.0, ge=0)  # COM_DISARM_LAND
    #: disarm when armed on the ground this long without taking off (0: never)
    disarm_preflight_s: float = num(10.0, ge=0)  # COM_DISARM_PRFLT
    max_mission_items: int = num(500, gt=0)
    # --- Position mode from MANUAL_CONTROL sticks (see Commander.manual_control)
    manual_max_speed_m_s: float = num(5.0, gt=0)  # MPC_VEL_MANUAL: MC, full stick
    #: climb / descent rate at full stick, MC and FW (the guidance's own limits, PX4's
    #: MPC_Z_VEL_MAX_UP/DN, also apply)
    manual_max_climb_m_s: float = num(3.0, gt=0)
    manual_max_descent_m_s: float = num(1.5, gt=0)
    manual_max_yaw_rate_deg_s: float = num(60.0, gt=0)  # MPC_MAN_Y_MAX: MC
    manual_max_turn_rate_deg_s: float = num(12.0, gt=0)  # FW course rate, full roll stick
    manual_deadzone: float = num(0.1, ge=0, lt=1)  # MAN_DEADZONE: fraction of full stick
    manual_max_tilt_deg: float = num(20.0, gt=0, lt=60)  # MPC_MAN_TILT_MAX: MC Altitude mode
    fw_manual_roll_max_deg: float = num(30.0, gt=0, lt=60)  # FW_MAN_R_MAX: FW Altitude mode
    # --- geofence (hitl_bridge.autopilot.commander.geofence)
    #: GF_ACTION on a breach: 0 none, 1 warning, 2 Hold, 3 Return, 5 Land (4, flight
    #: termination, is refused: the stand-in has no parachute to cut to)
    fence_action: int = num(2, ge=0, le=5)
    fence_max_hor_dist_m: float = num(0.0, ge=0)  # GF_MAX_HOR_DIST from home, 0 = off
    fence_max_ver_dist_m: float = num(0.0, ge=0)  # GF_MAX_VER_DIST above home, 0 = off

    # --- battery failsafe (the plant's pack, as the simulator reports it)
    bat_low_thr: float = num(0.15, ge=0, le=0.5)  # BAT_LOW_THR: remaining fraction
    bat_crit_thr: float = num(0.07, ge=0, le=0.5)  # BAT_CRIT_THR
    bat_emergency_thr: float = num(0.05, ge=0, le=0.5)  # BAT_EMERGEN_THR
    #: COM_LOW_BAT_ACT: 0 warning only (PX4's default), 2 Land at critical, 3 Return at
    #: critical and Land at emergency
    low_bat_action: int = num(0, ge=0, le=3)

    def validate(self) -> None:
        if not self.bat_emergency_thr <= self.bat_crit_thr <= self.bat_low_thr:
            raise Invalid("bat_emergency_thr <= bat_crit_thr <= bat_low_thr",
                          "thresholds in increasing order")
        if self.low_bat_action == 1:
            raise Invalid("low_bat_action", "0, 2 or 3 (PX4 has no action 1)", 1)
        if self.fence_action == 4:
            raise Invalid("fence_action", "0, 1, 2, 3 or 5 (4, flight termination, is not "
                          "simulated)", 4)

