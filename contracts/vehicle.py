"""MAVLink numbers both ends agree on: ArduPilot custom modes, results, the drop servo, mission items.

The SITL vehicles answer with these numbers and the ground station commands with them; neither
side owns them, so they live here, below both (docs/ARCHITECTURE.md, dependency rule). Plain ints
and floats, no pymavlink import: the numbers are MAVLink's and ArduPilot's own.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CopterMode",
    "PlaneMode",
    "MavResult",
    "MissionItem",
    "DROP_SERVO_CHANNEL",
    "DROP_SERVO_PWM_RELEASE",
    "MAV_CMD_NAV_WAYPOINT",
    "MAV_CMD_DO_SET_SERVO",
    "FRAME_GLOBAL_RELATIVE_ALT_INT",
]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_SET_SERVO = 183
FRAME_GLOBAL_RELATIVE_ALT_INT = 6


class CopterMode:
    """ArduCopter custom-mode numbers (HEARTBEAT.custom_mode)."""

    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9
    BRAKE = 17
    NAMES = {0: "STABILIZE", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 9: "LAND", 17: "BRAKE"}


class PlaneMode:
    """ArduPlane custom-mode numbers (HEARTBEAT.custom_mode)."""

    MANUAL = 0
    CIRCLE = 1
    FBWA = 5
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15
    NAMES = {0: "MANUAL", 1: "CIRCLE", 5: "FBWA", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 15: "GUIDED"}


class MavResult:
    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5


#: A tanker mission releases one retardant load with MAV_CMD_DO_SET_SERVO (183),
#: param1 = this servo channel, param2 = a PWM >= this value (ArduPilot payload-release style).
DROP_SERVO_CHANNEL = 9
DROP_SERVO_PWM_RELEASE = 1900


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, MAVLink numbers as they are (x/y = lat/lon * 1e7 for global frames)."""

    seq: int
    command: int
    frame: int = 6  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0
