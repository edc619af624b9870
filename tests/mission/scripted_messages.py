"""Scripted vehicle messages for the state-machine tests (no simulator, no socket).

Each builder encodes a message with the project dialect as the vehicle ``sysid`` would send it,
packs it to wire bytes and parses it back: the object a test feeds is what the ground station's
receiver would hand over (integer lat/lon in 1e-7 degrees, velocities in cm/s, text as sent).
:class:`RecordingActuator` and :class:`Bus` record what the machines do.
"""

from __future__ import annotations

import math

from contracts.dialect import mavlink
from contracts.vehicle import CopterMode, PlaneMode
from models.camera import measure
from models.geo import LocalFrame

_CUSTOM_MODE_ENABLED = 1
_ARMED = 128
_HOME_AMSL_M = 584.0


class VehicleScript:
    """Messages of one vehicle. ``frame``: the scenario's ENU frame (positions given in ENU)."""

    def __init__(self, sysid: int, frame: LocalFrame, tanker: bool):
        self.sysid, self.frame, self.tanker = sysid, frame, tanker
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self._parser = mavlink.MAVLink(None)
        self._detections = 0

    def _wire(self, msg):
        (back,) = self._parser.parse_buffer(msg.pack(self._mav))
        assert back.get_srcSystem() == self.sysid
        return back

    def heartbeat(self, custom_mode: int | None = None, armed: bool = True):
        kind = mavlink.MAV_TYPE_FIXED_WING if self.tanker else mavlink.MAV_TYPE_QUADROTOR
        if custom_mode is None:
            custom_mode = PlaneMode.GUIDED if self.tanker else CopterMode.GUIDED
        base = _CUSTOM_MODE_ENABLED | (_ARMED if armed else 0)
        return self._wire(self._mav.heartbeat_encode(kind, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base, custom_mode,
                                                     mavlink.MAV_STATE_ACTIVE))

    def position(self, t_s: float, e_m: float, n_m: float, u_m: float, ve_m_s: float = 0.0, vn_m_s: float = 0.0,
                 heading_deg: float | None = None):
        """GLOBAL_POSITION_INT at sim time ``t_s`` (its ``time_boot_ms`` is the fleet's clock)."""
        lat, lon, _ = self.frame.to_latlon(e_m, n_m)
        if heading_deg is None:
            heading_deg = math.degrees(math.atan2(ve_m_s, vn_m_s)) % 360.0 if math.hypot(ve_m_s, vn_m_s) > 0 else 0.0
        return self._wire(self._mav.global_position_int_encode(
            int(round(t_s * 1000)), int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round((_HOME_AMSL_M + u_m) * 1000)), int(round(u_m * 1000)),
            int(round(vn_m_s * 100)), int(round(ve_m_s * 100)), 0, int(round(heading_deg * 100)) % 36000))

    def mission_current(self, seq: int, total: int = 0):
        return self._wire(self._mav.mission_current_encode(seq, total))

    def item_reached(self, seq: int):
        return self._wire(self._mav.mission_item_reached_encode(seq))

    def mission_ack(self, accepted: bool = True):
        result = mavlink.MAV_MISSION_ACCEPTED if accepted else mavlink.MAV_MISSION_ERROR
        return self._wire(self._mav.mission_ack_encode(255, 190, result, 0))

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO):
        return self._wire(self._mav.statustext_encode(severity, text.encode()))

    def fire_detection(self, t_s: float, scout_enu, fire_x, angle_std_rad: float = 0.01, r_std: float = 0.5,
                       u_std: float = 0.5, theta_std_rad: float = 0.1, intensity_kw_m: float = 800.0):
        """FIRE_DETECTION of a fire with state ``fire_x = [qe, qn, R, U, theta]`` seen from
        ``scout_enu``: the noise-free measurement ``models.camera.measure``."""
        z = measure(fire_x, scout_enu)
        lat, lon, _ = self.frame.to_latlon(scout_enu[0], scout_enu[1])
        self._detections += 1
        return self._wire(self._mav.fire_detection_encode(
            int(round(t_s * 1e6)), self._detections, self.sysid, *map(float, scout_enu),
            int(round(lat * 1e7)), int(round(lon * 1e7)), *map(float, z), intensity_kw_m,
            angle_std_rad, r_std, u_std, theta_std_rad))


class RecordingActuator:
    """The machines' commands, as they were given (no rounding)."""

    def __init__(self):
        self.calls: list[tuple] = []

    def start_scout(self, sysid, alt_m):
        self.calls.append(("start_scout", sysid, alt_m))

    def start_tanker(self, sysid, alt_m):
        self.calls.append(("start_tanker", sysid, alt_m))

    def goto(self, sysid, e_m, n_m, alt_m):
        self.calls.append(("goto", sysid, float(e_m), float(n_m), alt_m))

    def stage(self, sysid, e_m, n_m, alt_m):
        self.calls.append(("stage", sysid, float(e_m), float(n_m), alt_m))

    def fly_mission(self, sysid, items):
        self.calls.append(("fly_mission", sysid, list(items)))

    def take(self) -> list[tuple]:
        """The calls since the last take."""
        out, self.calls = self.calls, []
        return out


class Bus:
    """The sink: every (key, payload) published."""

    def __init__(self):
        self.sent: list[tuple[str, dict]] = []

    def __call__(self, key: str, payload: dict) -> None:
        self.sent.append((key, payload))

    def on(self, key: str) -> list[dict]:
        return [p for k, p in self.sent if k == key]
