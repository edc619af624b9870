"""Pieces both onboard autopilots share: maths helpers, the navigation state, mission decoding
and the mission sequencer (ArduPilot semantics: item 0 is home, DO items run in sequence
when reached, events for the MAVLink endpoint).

Plain floats and ``math`` throughout: these run at the autopilot rate for every vehicle, and
numpy's per-call overhead on 2-vectors would cost more than the arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from contracts.vehicle import MavResult, MissionItem
from models.aircraft import G_M_S2
from models.geo import LocalFrame

from ..vehicle_api import VehicleEvent

__all__ = [
    "G",
    "MavCmd",
    "NavState",
    "wrap_pi",
    "clip",
    "sqrt_controller",
    "l1_lateral_accel",
    "ItemTarget",
    "decode_item_position",
    "MissionSequencer",
]

G = G_M_S2


class MavCmd:
    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178
    DO_SET_SERVO = 183
    NAV_CMDS = frozenset({16, 17, 18, 19, 20, 21, 22})


@dataclass
class NavState:
    """What an autopilot sees each tick (ENU metres from home, SI units, yaw from north cw)."""

    t_s: float = 0.0
    e_m: float = 0.0
    n_m: float = 0.0
    u_m: float = 0.0  # altitude above home
    ve_m_s: float = 0.0
    vn_m_s: float = 0.0
    vu_m_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    p_rad_s: float = 0.0
    q_rad_s: float = 0.0
    r_rad_s: float = 0.0
    airspeed_m_s: float = 0.0
    agl_m: float = 0.0  # height of the lowest point above ground (0 = touching)
    alpha_rad: float = 0.0
    beta_rad: float = 0.0


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def sqrt_controller(err: float, kp: float, accel_max: float) -> float:
    """ArduPilot's sqrt controller: linear near zero, ``sqrt(2 a |e|)`` far away, so a vehicle
    commanded towards a point decelerates at ``accel_max`` and arrives without overshoot."""
    if accel_max <= 0.0 or kp <= 0.0:
        return err * kp
    lin = accel_max / (kp * kp)  # where the two branches meet with equal slope
    if abs(err) <= lin:
        return err * kp
    s = math.sqrt(2.0 * accel_max * (abs(err) - lin / 2.0))
    return s if err > 0 else -s


def l1_lateral_accel(e, n, ve, vn, a_e, a_n, b_e, b_n, l1_m) -> float:
    """L1 guidance (Park, Deyst & How 2004; ArduPlane's AP_L1_Control) along the leg a -> b.

    Returns the lateral acceleration demand (m/s^2, positive = turn right). The reference point
    lies on the leg ``l1_m`` ahead of the vehicle's projection, ``a = 2 V^2 sin(eta) / L1``.
    """
    vg = math.hypot(ve, vn)
    if vg < 1.0:
        return 0.0
    le, ln = b_e - a_e, b_n - a_n
    leg = math.hypot(le, ln)
    if leg < 1e-6:
        te, tn = b_e - e, b_n - n
    else:
        ue, un = le / leg, ln / leg
        along = (e - a_e) * ue + (n - a_n) * un
        cross = (e - a_e) * un - (n - a_n) * ue  # positive = right of the leg
        ahead = math.sqrt(max(l1_m * l1_m - cross * cross, 0.0))
        s = max(along, 0.0) + ahead if abs(cross) < l1_m else max(along, 0.0)
        te = a_e + ue * s - e
        tn = a_n + un * s - n
    eta = wrap_pi(math.atan2(te, tn) - math.atan2(ve, vn))
    eta = clip(eta, -math.pi / 2, math.pi / 2)
    return 2.0 * vg * vg * math.sin(eta) / max(l1_m, 1.0)


@dataclass(frozen=True)
class ItemTarget:
    """A mission item's position in ENU (None where the item says "here": lat = lon = 0)."""

    e_m: float | None
    n_m: float | None
    alt_m: float | None  # above home


_GLOBAL_AMSL = {0, 5}
_GLOBAL_REL = {3, 6}
_GLOBAL_TERRAIN = {10, 11}  # terrain is flat at home altitude in the SITL


def decode_item_position(item: MissionItem, frame: LocalFrame) -> ItemTarget:
    """Mission item x/y/z -> ENU. x/y are lat/lon * 1e7 (MISSION_ITEM_INT); z per MAV_FRAME."""
    if item.x == 0 and item.y == 0:
        e = n = None
    else:
        e, n, _ = frame.to_enu(item.x * 1e-7, item.y * 1e-7)
    if item.frame in _GLOBAL_AMSL:
        alt = item.z - frame.alt0_m
    else:  # relative-alt, terrain-alt and anything else: above home
        alt = item.z
    if alt == 0.0 and item.command not in (MavCmd.NAV_LAND,) and item.frame in _GLOBAL_REL:
        alt = None  # ArduPilot: altitude 0 on a nav item means "keep the current altitude"
    return ItemTarget(e, n, alt)


def _sanitized(item: MissionItem) -> MissionItem:
    """Non-finite params read as 0 (ArduPilot's "unset"); a non-finite z as 0 (= "current altitude")."""
    bad = {k: 0.0 for k in ("param1", "param2", "param3", "param4", "z") if not math.isfinite(getattr(item, k))}
    return dataclasses.replace(item, **bad) if bad else item


class MissionSequencer:
    """Mission storage and the item pointer with ArduPilot's conventions.

    Subclasses (the autopilots) implement ``_start_nav(seq, item)`` (set up a NAV item; call
    ``nav_done()`` when it completes) and ``_run_do(seq, item)`` (a DO item, instantaneous),
    and ``_mission_complete()``.
    """

    def __init__(self, frame: LocalFrame):
        self.frame = frame
        self.items: list[MissionItem] = []
        self.current_seq = 0
        self.events: list[VehicleEvent] = []
        self.t_s = 0.0
        self._active = False

    # -- events
    def emit(self, kind: str, seq: int = -1, text: str = "", severity: int = 6, footprint=None) -> None:
        self.events.append(VehicleEvent(self.t_s, kind, seq, text, severity, footprint))

    def say(self, text: str, severity: int = 6) -> None:
        self.emit("statustext", text=text[:50], severity=severity)

    # -- mission storage
    def set_mission(self, items: list[MissionItem]) -> None:
        self.items = sorted((_sanitized(it) for it in items), key=lambda it: it.seq)
        flagged = [it.seq for it in self.items if it.current]
        self.current_seq = flagged[0] if flagged and flagged[0] > 0 else (1 if len(self.items) > 1 else 0)
        if self._active:  # uploaded while running: continue on the new mission (home is never flown)
            self._begin(max(self.current_seq, 1))

    def set_current(self, seq: int) -> int:
        if not 0 <= seq < max(len(self.items), 1):
            return MavResult.DENIED
        self.current_seq = max(seq, 1) if len(self.items) > 1 else seq
        self.emit("mission_current", seq=self.current_seq)
        if self._active:
            self._begin(max(self.current_seq, 1))
        return MavResult.ACCEPTED

    # -- execution
    def mission_start(self) -> bool:
        """Enter AUTO: run from the current item (item 0 = home is skipped). False if empty."""
        if len(self.items) <= 1:
            self.say("Mission: no items")
            return False
        self._active = True
        self._begin(max(self.current_seq, 1))
        return True

    def mission_stop(self) -> None:
        self._active = False

    def _begin(self, seq: int) -> None:
        """Run DO items from ``seq`` until a NAV item starts (or the mission ends)."""
        while self._active:
            if seq >= len(self.items):
                self._active = False
                self._mission_complete()
                return
            item = self.items[seq]
            self.current_seq = seq
            self.emit("mission_current", seq=seq)
            if item.command in MavCmd.NAV_CMDS:
                self._start_nav(seq, item)
                return
            self._run_do(seq, item)
            self.emit("item_reached", seq=seq)
            seq += 1

    def nav_done(self) -> None:
        """The current NAV item is complete: report it and move on."""
        if not self._active:
            return
        self.emit("item_reached", seq=self.current_seq)
        self._begin(self.current_seq + 1)

    def _start_nav(self, seq: int, item: MissionItem) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _run_do(self, seq: int, item: MissionItem) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _mission_complete(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
