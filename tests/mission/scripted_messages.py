"""Scripted vehicle messages for the state-machine tests (no simulator, no socket).

Each builder encodes a message with the project dialect as the vehicle ``sysid`` would send it,
packs it to wire bytes and parses it back: the object a test feeds is what the ground station's
receiver would hand over (integer lat/lon in 1e-7 degrees, velocities in cm/s, text as sent).
:class:`Bus` records what the machines publish (``mission.actuator.RecordingActuator`` what they command);
``fallen_throw_m`` and ``bank_limited_radius_m`` are the by-hand references the tests check against;
:class:`RecordingPlanner` stands in for the planner where the dispatch, not the plan, is the subject.
"""

from __future__ import annotations

import math

from contracts.dialect import mavlink
from contracts.vehicle import CopterMode, PlaneMode
from models.camera import measure
from models.geo import LocalFrame
from planner.types import Allocation, DropPoint, WaypointPlan

G = 9.80665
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


class Bus:
    """The sink: every (key, payload) published."""

    def __init__(self):
        self.sent: list[tuple[str, dict]] = []

    def __call__(self, key: str, payload: dict) -> None:
        self.sent.append((key, payload))

    def on(self, key: str) -> list[dict]:
        return [p for k, p in self.sent if k == key]


def fallen_throw_m(v0: float, h: float, tau: float = 1.2, dt: float = 1e-4) -> float:
    """Retardant released at ``v0`` from ``h``: vacuum fall, horizontal speed decaying with tau, stepped."""
    x = z = vz = 0.0
    vx = v0
    while z < h:
        x += vx * dt
        vx -= vx / tau * dt
        vz += G * dt
        z += vz * dt
    return x


def bank_limited_radius_m(tankers) -> float:
    """The coordinated level turn at cruise and the bank limit, ``v^2 / (g tan(bank))``."""
    return tankers.cruise_speed_m_s ** 2 / (G * math.tan(math.radians(tankers.bank_max_deg)))


def on_loiter_circle(staging_en, tankers) -> tuple[float, float]:
    """The north point of a tanker's loiter circle about ``staging_en`` (radius: the SITL's
    WP_LOITER_RAD); flying clockwise there is flying east (``ve_m_s`` = cruise)."""
    from models.aircraft import holding_radius_m

    return staging_en[0], staging_en[1] + holding_radius_m(tankers.cruise_speed_m_s, tankers.bank_max_deg)


class RecordingPlanner:
    """Answers every dispatch request with one drop point on the fire, flown east, bound ``t_ub_s``."""

    def __init__(self, t_ub_s: float):
        self.t_ub_s = t_ub_s
        self.requests = []

    def plan(self, track, free_tankers, tracker, tankers):
        self.requests.append((track.id, list(free_tankers)))
        e, n = map(float, track.position_m)
        pt = DropPoint(e_m=e, n_m=n, track_ids=(track.id,), arrival_bound_s=self.t_ub_s, teb=0.7,
                       heading_rad=math.pi / 2)
        plan = WaypointPlan(points=(pt,), t_ub_s=self.t_ub_s, guarantee=0.95, cut_reason=None, order=(track.id,),
                            path_length_m=4000.0, tanker_id=free_tankers[0])
        return Allocation(tanker_id=free_tankers[0], plan=plan, tried=())
