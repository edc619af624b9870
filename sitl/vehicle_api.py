"""The contract between a simulated vehicle (JSBSim + onboard autopilot) and its MAVLink endpoint.

``sitl/vehicles.py`` implements :class:`SimVehicle` for the F450 scout and the C130 tanker;
``sitl/mavlink_vehicle.py`` speaks MAVLink for any object satisfying it; the lockstep runner
steps both. Nothing here knows MAVLink framing: commands and mission items use MAVLink's
numbers (MAV_CMD, MAV_FRAME, MAV_RESULT, ArduPilot custom modes) as plain ints and floats.

Optional members (not in the Protocol, so older vehicles still satisfy it; the endpoint uses
them when present):

* ``home_enu_m`` -- ``(e, n[, u])`` of the vehicle's home (item 0 of a mission download, and
  HOME_POSITION); without it the endpoint takes ``ap.home`` or the start position on the ground.
* ``do_set_servo(channel, pwm) -> int`` -- COMMAND_LONG DO_SET_SERVO outside a mission (a
  tanker's immediate release); without it the command is answered UNSUPPORTED.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from .world import DropFootprint

__all__ = [
    "CopterMode",
    "PlaneMode",
    "MavResult",
    "MissionItem",
    "VehicleEvent",
    "SimVehicle",
    "DROP_SERVO_CHANNEL",
    "DROP_SERVO_PWM_RELEASE",
]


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


@dataclass(frozen=True)
class VehicleEvent:
    """Something the autopilot did that the endpoint or the runner must report or apply.

    kind: "item_reached" (seq), "mission_current" (seq), "drop" (footprint: apply to the world),
    "statustext" (text, severity), "landed", "battery_low".
    """

    t_s: float
    kind: str
    seq: int = -1
    text: str = ""
    severity: int = 6  # MAV_SEVERITY_INFO
    footprint: DropFootprint | None = None


@runtime_checkable
class SimVehicle(Protocol):
    """What the MAVLink endpoint and the runner may use of a vehicle."""

    sysid: int
    kind: str  # "scout" | "tanker"
    mav_type: int  # MAV_TYPE_QUADROTOR (2) | MAV_TYPE_FIXED_WING (1)

    # -- time
    @property
    def t_s(self) -> float: ...
    def step_to(self, t_s: float) -> None:
        """Advance JSBSim and the autopilot (at the scenario's rates) up to sim time ``t_s``."""

    # -- state (ENU metres from home, SI units)
    @property
    def position_enu_m(self): ...  # np.ndarray (3,)
    @property
    def velocity_enu_m_s(self): ...  # np.ndarray (3,)
    @property
    def attitude_rad(self) -> tuple[float, float, float]: ...  # roll, pitch, yaw (yaw from north, cw)
    @property
    def body_rates_rad_s(self) -> tuple[float, float, float]: ...
    @property
    def lat_deg(self) -> float: ...
    @property
    def lon_deg(self) -> float: ...
    @property
    def alt_amsl_m(self) -> float: ...
    @property
    def relative_alt_m(self) -> float: ...
    @property
    def groundspeed_m_s(self) -> float: ...
    @property
    def airspeed_m_s(self) -> float: ...
    @property
    def heading_deg(self) -> float: ...
    @property
    def throttle_pct(self) -> float: ...
    @property
    def armed(self) -> bool: ...
    @property
    def custom_mode(self) -> int: ...
    @property
    def mode_name(self) -> str: ...
    @property
    def landed_state(self) -> int: ...  # MAV_LANDED_STATE: 1 on ground, 2 in air, 3 takeoff, 4 landing
    @property
    def battery_remaining_pct(self) -> int: ...
    @property
    def battery_voltage_v(self) -> float: ...
    @property
    def battery_current_a(self) -> float: ...
    @property
    def battery_time_left_s(self) -> float: ...
    @property
    def mission_current_seq(self) -> int: ...
    @property
    def loads_remaining(self) -> int: ...  # retardant loads (tankers; 0 for scouts)

    # -- commands: return a MavResult value
    def arm(self, arm: bool, force: bool = False) -> int: ...
    def set_mode(self, custom_mode: int) -> int: ...
    def takeoff(self, alt_m: float) -> int: ...
    def goto(self, e_m: float, n_m: float, alt_m: float) -> int: ...  # GUIDED target, alt above home
    def set_speed(self, speed_m_s: float) -> int: ...
    def set_mission(self, items: list[MissionItem]) -> None: ...  # item 0 = home (ArduPilot)
    def set_mission_current(self, seq: int) -> int: ...

    # -- parameters (ArduPilot-style names; values are floats)
    @property
    def params(self) -> dict[str, float]: ...
    def set_param(self, name: str, value: float) -> bool: ...

    # -- events since the last call
    def pop_events(self) -> list[VehicleEvent]: ...
