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

from contracts.vehicle import MissionItem
from models.world import DropFootprint

__all__ = ["VehicleEvent", "SimVehicle"]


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
