"""Onboard autopilot of the F450 scout: ArduCopter-like modes over a
position -> velocity -> attitude -> body-rate cascade.

The innermost loop is the F450 model's own rate controller (``fcs/ScasEngage``: rate PIDs at
the JSBSim frame rate, references ``0.75 rad/s x fcs/{aileron,elevator,rudder}-cmd-norm``);
this module runs at the autopilot rate and closes the three outer loops:

* position (sqrt controller, so the copter brakes at ``WPNAV_ACCEL`` and stops on a point)
  -> horizontal velocity demand capped at ``WPNAV_SPEED``;
* velocity PI -> horizontal acceleration -> lean angles (capped at ``ANGLE_MAX``), with the
  yaw taken from ``WP_YAW_BEHAVIOR``;
* attitude P -> Euler rates -> body rates, and a climb-rate PI on the collective with the
  hover throttle ``MOT_THST_HOVER`` as feed-forward and ``1 / (cos roll cos pitch)`` tilt
  compensation.

Deviations from ArduCopter (kept small on purpose): ALT_HOLD and STABILIZE have no pilot,
so they behave like LOITER (hold the position where the mode was entered); arming is allowed
in AUTO, and an armed copter on the ground in AUTO starts its mission at once (ArduCopter
waits for throttle-up); no terrain following, no fences, no EKF (the state is truth).
"""

from __future__ import annotations

import math

from contracts.vehicle import CopterMode, MavResult, MissionItem
from models.geo import LocalFrame

from .guidance import G, MavCmd, MissionSequencer, NavState, clip, decode_item_position, sqrt_controller, wrap_pi

__all__ = ["CopterAutopilot", "COPTER_DEFAULT_PARAMS", "COPTER_PARAM_RANGES", "RATE_PER_UNIT_RAD_S"]

#: F450 FCS: body-rate reference per unit of aileron/elevator/rudder command.
RATE_PER_UNIT_RAD_S = 0.75

COPTER_DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0,
    "WPNAV_SPEED": 1000.0,  # cm/s, horizontal speed in AUTO/GUIDED
    "WPNAV_SPEED_UP": 250.0,  # cm/s
    "WPNAV_SPEED_DN": 150.0,  # cm/s
    "WPNAV_ACCEL": 250.0,  # cm/s/s
    "WPNAV_RADIUS": 200.0,  # cm, waypoint acceptance radius
    "WP_YAW_BEHAVIOR": 2.0,  # 0 keep, 1 face next wp, 2 face next wp except RTL, 3 face along GPS course
    "RTL_ALT": 1500.0,  # cm, minimum return altitude
    "RTL_LOIT_TIME": 2000.0,  # ms hover over home before landing
    "LAND_SPEED": 50.0,  # cm/s, final descent
    "LAND_SPEED_HIGH": 0.0,  # cm/s above LAND_ALT_LOW (0: WPNAV_SPEED_DN)
    "LAND_ALT_LOW": 1000.0,  # cm
    "ANGLE_MAX": 3000.0,  # cdeg, max lean
    "MOT_THST_HOVER": 0.42,  # hover collective of the JSBSim F450 at 584 m AMSL (0.49 at 285 m in its test)
    "MOT_SPIN_ARM": 0.08,  # collective when armed on the ground
    "DISARM_DELAY": 10.0,  # s, auto-disarm when armed and idle on the ground (0: never)
    "PSC_POSXY_P": 1.0,
    "PSC_VELXY_P": 2.0,
    "PSC_VELXY_I": 0.5,
    "PSC_POSZ_P": 1.0,
    "PSC_VELZ_P": 0.12,
    "PSC_VELZ_I": 0.08,
    "ATC_ANG_RLL_P": 5.0,
    "ATC_ANG_PIT_P": 5.0,
    "ATC_ANG_YAW_P": 2.0,
    "BATT_CAPACITY": 5000.0,  # mAh
    "BATT_LOW_VOLT": 14.0,
}

#: Accepted ranges (ArduCopter's where it documents them; gains: non-negative and bounded).
COPTER_PARAM_RANGES: dict[str, tuple[float, float]] = {
    "SYSID_THISMAV": (1, 255), "WPNAV_SPEED": (20, 2000), "WPNAV_SPEED_UP": (10, 1000),
    "WPNAV_SPEED_DN": (10, 500), "WPNAV_ACCEL": (50, 500), "WPNAV_RADIUS": (5, 1000), "WP_YAW_BEHAVIOR": (0, 3),
    "RTL_ALT": (200, 300000), "RTL_LOIT_TIME": (0, 60000), "LAND_SPEED": (30, 200), "LAND_SPEED_HIGH": (0, 500),
    "LAND_ALT_LOW": (100, 10000), "ANGLE_MAX": (1000, 4500), "MOT_THST_HOVER": (0.2, 0.8), "MOT_SPIN_ARM": (0, 0.2),
    "DISARM_DELAY": (0, 127), "PSC_POSXY_P": (0, 5), "PSC_VELXY_P": (0, 10), "PSC_VELXY_I": (0, 5),
    "PSC_POSZ_P": (0, 5), "PSC_VELZ_P": (0, 1), "PSC_VELZ_I": (0, 1), "ATC_ANG_RLL_P": (0, 20),
    "ATC_ANG_PIT_P": (0, 20), "ATC_ANG_YAW_P": (0, 20), "BATT_CAPACITY": (0, 1e6), "BATT_LOW_VOLT": (0, 100),
}

_LANDED, _IN_AIR, _TAKEOFF, _LANDING = 1, 2, 3, 4
_FLYABLE = frozenset(CopterMode.NAMES)


class CopterAutopilot(MissionSequencer):
    """Modes, missions and the control cascade. ``update(s)`` -> ``(roll, pitch, yaw, collective)``
    commands in F450 units (normalised rate references and collective), plus ``scas`` on/off."""

    def __init__(self, frame: LocalFrame, rate_hz: float, params: dict[str, float] | None = None):
        super().__init__(frame)
        self.dt = 1.0 / rate_hz
        self.params = dict(COPTER_DEFAULT_PARAMS)
        if params:
            self.params.update(params)
        self.mode = CopterMode.LOITER
        self.armed = False
        self.landed_state = _LANDED
        self.home = (0.0, 0.0)  # ENU of the launch point (set at arming)
        self.tgt_e = self.tgt_n = 0.0
        self.tgt_alt = 0.0
        self.tgt_yaw: float | None = None
        self.speed_m_s: float | None = None  # DO_CHANGE_SPEED / set_speed override
        self._s = NavState()
        self._phase = "idle"  # per-mode phase: idle, climb, goto, hold, descend, ...
        self._phase_t = 0.0
        self._nav_cmd = 0
        self._nav_radius = 2.0
        self._hold_s = 0.0
        self._reached_t: float | None = None
        self._land_detect_t = 0.0
        self._ground_idle_t = 0.0
        self._ivx = self._ivy = 0.0
        self._ivz = 0.0
        self._vx_d = self._vy_d = 0.0
        self.out = (0.0, 0.0, 0.0, 0.0)
        self.scas = False
        self.crashed = False

    # ------------------------------------------------------------------ commands
    def set_param(self, name: str, value: float) -> bool:
        """False for an unknown name or a value outside ``COPTER_PARAM_RANGES`` (PARAM_VALUE then
        reports the unchanged value, as ArduPilot does)."""
        lo, hi = COPTER_PARAM_RANGES.get(name, (None, None))
        if name not in self.params or lo is None or not lo <= value <= hi:
            return False
        self.params[name] = float(value)
        return True

    def arm(self, arm: bool, force: bool = False) -> int:
        s = self._s
        if arm:
            if self.armed:
                return MavResult.ACCEPTED
            if self.crashed:
                return MavResult.FAILED
            if self.mode in (CopterMode.RTL, CopterMode.LAND) and not force:
                self.say("Arm: Mode not armable", 3)
                return MavResult.FAILED
            self.armed = True
            self.home = (s.e_m, s.n_m)
            self._ground_idle_t = s.t_s
            self._reset_integrators()
            self.say("Arming motors")
            if self.mode == CopterMode.AUTO:
                self.mission_start()
            return MavResult.ACCEPTED
        if not self.armed:
            return MavResult.ACCEPTED
        if self.landed_state != _LANDED and not force:
            self.say("Disarm: not landed", 3)
            return MavResult.FAILED
        self._disarm("Disarming motors")
        return MavResult.ACCEPTED

    def set_mode(self, mode: int) -> int:
        if mode not in _FLYABLE:
            return MavResult.UNSUPPORTED
        if mode == self.mode:
            return MavResult.ACCEPTED  # ArduPilot: re-selecting the current mode changes nothing
        s = self._s
        prev = self.mode
        self.mode = mode
        if prev == CopterMode.AUTO and mode != CopterMode.AUTO:
            self.mission_stop()
        self._phase_t = s.t_s
        if mode == CopterMode.AUTO:
            if self.armed and not self.mission_start():
                self.mode = prev
                return MavResult.FAILED
        elif mode == CopterMode.RTL:
            self._enter_rtl()
        elif mode == CopterMode.LAND:
            self._start_land(s.e_m, s.n_m)
        elif mode == CopterMode.GUIDED:
            self._hold_here()
        else:  # LOITER, BRAKE, ALT_HOLD, STABILIZE: hold where we are
            self._hold_here()
        return MavResult.ACCEPTED

    def takeoff(self, alt_m: float) -> int:
        if self.mode != CopterMode.GUIDED or not self.armed or self.landed_state != _LANDED:
            return MavResult.FAILED
        if not 0.5 <= alt_m <= 5000.0:
            return MavResult.DENIED
        self._start_takeoff(alt_m)
        return MavResult.ACCEPTED

    def goto(self, e_m: float, n_m: float, alt_m: float) -> int:
        if self.mode != CopterMode.GUIDED or not self.armed or self.landed_state == _LANDED:
            return MavResult.FAILED
        if not all(math.isfinite(v) for v in (e_m, n_m, alt_m)):
            return MavResult.DENIED
        self.tgt_e, self.tgt_n, self.tgt_alt = e_m, n_m, max(alt_m, 1.0)
        self._phase = "goto"
        return MavResult.ACCEPTED

    def set_speed(self, speed_m_s: float) -> int:
        if not math.isfinite(speed_m_s) or speed_m_s <= 0.0:
            return MavResult.DENIED
        self.speed_m_s = min(speed_m_s, 20.0)
        return MavResult.ACCEPTED

    # ------------------------------------------------------------------ mode helpers
    def _hold_here(self) -> None:
        s = self._s
        self.tgt_e, self.tgt_n = s.e_m, s.n_m
        self.tgt_alt = s.u_m
        self._phase = "hold" if self.landed_state != _LANDED else "idle"

    def _start_takeoff(self, alt_m: float) -> None:
        s = self._s
        self.tgt_e, self.tgt_n, self.tgt_alt = s.e_m, s.n_m, alt_m
        self.tgt_yaw = s.yaw_rad
        self._phase = "takeoff"
        self.landed_state = _TAKEOFF
        self._reset_integrators()

    def _start_land(self, e_m: float, n_m: float) -> None:
        self.tgt_e, self.tgt_n = e_m, n_m
        self._phase = "land"
        if self.landed_state != _LANDED:
            self.landed_state = _LANDING

    def _disarm(self, text: str) -> None:
        self.armed = False
        self.scas = False
        self.landed_state = _LANDED
        self._phase = "idle"
        self.mission_stop()
        self.say(text)

    def _reset_integrators(self) -> None:
        self._ivx = self._ivy = 0.0
        self._vx_d = self._vy_d = 0.0
        self._ivz = 0.0

    def _cruise_speed(self) -> float:
        return self.speed_m_s if self.speed_m_s else self.params["WPNAV_SPEED"] / 100.0

    # ------------------------------------------------------------------ mission
    def _start_nav(self, seq: int, item: MissionItem) -> None:
        s = self._s
        tgt = decode_item_position(item, self.frame)
        e = s.e_m if tgt.e_m is None else tgt.e_m
        n = s.n_m if tgt.n_m is None else tgt.n_m
        alt = s.u_m if tgt.alt_m is None else tgt.alt_m
        cmd = item.command
        self._nav_cmd = cmd
        self._reached_t = None
        self._hold_s = 0.0
        if cmd == MavCmd.NAV_TAKEOFF:
            alt = max(alt, 1.0)
            if self.landed_state == _LANDED:
                self._start_takeoff(alt)
            else:
                self.tgt_alt = max(alt, s.u_m)
                self._phase = "goto"
                self.tgt_e, self.tgt_n = s.e_m, s.n_m
        elif cmd == MavCmd.NAV_RETURN_TO_LAUNCH:
            self._enter_rtl()
        elif cmd == MavCmd.NAV_LAND:
            self._start_land(e, n)
            self._phase = "land_goto" if math.hypot(e - s.e_m, n - s.n_m) > 1.0 else "land"
        else:  # WAYPOINT, LOITER_UNLIM, LOITER_TIME, LOITER_TURNS: fly there first
            self.tgt_e, self.tgt_n, self.tgt_alt = e, n, max(alt, 1.0)
            self._phase = "goto"
            r = item.param2 if cmd == MavCmd.NAV_WAYPOINT else 0.0
            self._nav_radius = r if r > 0.0 else self.params["WPNAV_RADIUS"] / 100.0
            if cmd in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME):
                self._hold_s = max(item.param1, 0.0)

    def _enter_rtl(self) -> None:
        """RTL: climb to RTL_ALT (or stay higher), fly home, hover RTL_LOIT_TIME, land."""
        s = self._s
        self._phase = "rtl_climb"
        self.tgt_e, self.tgt_n = s.e_m, s.n_m
        self.tgt_alt = max(s.u_m, self.params["RTL_ALT"] / 100.0)

    def _run_do(self, seq: int, item: MissionItem) -> None:
        if item.command == MavCmd.DO_CHANGE_SPEED and item.param2 > 0.0:
            self.set_speed(item.param2)

    def _mission_complete(self) -> None:
        self.say("Mission complete")
        if self.landed_state != _LANDED:
            self._hold_here()

    def _verify_nav(self, s: NavState) -> None:
        """Advance the AUTO mission when the current NAV item is done."""
        cmd = self._nav_cmd
        if cmd == MavCmd.NAV_TAKEOFF:
            if self._phase in ("hold", "goto") and s.u_m >= self.tgt_alt - 1.0:
                self.nav_done()
        elif cmd in (MavCmd.NAV_WAYPOINT, MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LOITER_TURNS):
            if self._reached_t is None:
                d = math.hypot(self.tgt_e - s.e_m, self.tgt_n - s.n_m)
                if d <= self._nav_radius and abs(self.tgt_alt - s.u_m) <= max(self._nav_radius, 1.0):
                    self._reached_t = s.t_s
            if self._reached_t is not None and s.t_s - self._reached_t >= self._hold_s:
                self.nav_done()
        # LOITER_UNLIM never completes; RTL and LAND end in "landed" (mission stops at disarm)

    # ------------------------------------------------------------------ the loop
    def update(self, s: NavState) -> tuple[float, float, float, float]:
        self._s = s
        self.t_s = s.t_s
        if not self.armed:
            self.scas = False
            self.out = (0.0, 0.0, 0.0, 0.0)
            return self.out
        if self.landed_state == _LANDED:
            return self._ground_idle(s)
        self._guidance(s)
        self.out = self._control(s)
        return self.out

    def _ground_idle(self, s: NavState) -> tuple[float, float, float, float]:
        """Armed on the ground: motors at spin-arm, no attitude loops (no integrator wind-up)."""
        self.scas = False
        delay = self.params["DISARM_DELAY"]
        if delay > 0.0 and s.t_s - self._ground_idle_t > delay:
            self._disarm("Auto disarm")
            return self.out
        self.out = (0.0, 0.0, 0.0, self.params["MOT_SPIN_ARM"])
        return self.out

    def _guidance(self, s: NavState) -> None:
        """Phase logic: what target the cascade tracks this tick."""
        ph = self._phase
        if ph not in ("takeoff", "land") and self.landed_state in (_TAKEOFF, _LANDING):
            self.landed_state = _IN_AIR  # a new command ended the take-off or the landing
        if ph == "takeoff":
            if s.u_m >= self.tgt_alt - 1.0:
                self.landed_state = _IN_AIR
                self._phase = "hold"
                if self.mode == CopterMode.GUIDED:
                    self.say("Takeoff complete")
        elif ph == "rtl_climb":
            if s.u_m >= self.tgt_alt - 1.0:
                self.tgt_e, self.tgt_n = self.home
                self._phase = "rtl_return"
        elif ph == "rtl_return":
            if math.hypot(self.tgt_e - s.e_m, self.tgt_n - s.n_m) < 1.0:
                self._phase = "rtl_loiter"
                self._phase_t = s.t_s
        elif ph == "rtl_loiter":
            if s.t_s - self._phase_t >= self.params["RTL_LOIT_TIME"] / 1000.0:
                self._start_land(*self.home)
        elif ph == "land_goto":
            if math.hypot(self.tgt_e - s.e_m, self.tgt_n - s.n_m) < 1.0:
                self._phase = "land"
        if self._phase == "land":
            self.landed_state = _LANDING
            self._land_detector(s)
        if self.mode == CopterMode.AUTO and self._active:
            self._verify_nav(s)

    def _land_detector(self, s: NavState) -> None:
        if s.agl_m < 0.3 and abs(s.vu_m_s) < 0.3:
            if self._land_detect_t == 0.0:
                self._land_detect_t = s.t_s
            elif s.t_s - self._land_detect_t > 1.0:
                self._land_detect_t = 0.0
                was_auto = self.mode == CopterMode.AUTO and self._active
                seq = self.current_seq
                self.emit("landed")
                if was_auto:
                    self.emit("item_reached", seq=seq)
                self._disarm("Landed, disarming")
        else:
            self._land_detect_t = 0.0

    def _vertical_demand(self, s: NavState) -> float:
        p = self.params
        up = p["WPNAV_SPEED_UP"] / 100.0
        if self._phase == "land":
            high = (p["LAND_SPEED_HIGH"] or p["WPNAV_SPEED_DN"]) / 100.0
            return -(p["LAND_SPEED"] / 100.0 if s.agl_m < p["LAND_ALT_LOW"] / 100.0 else high)
        dn = p["WPNAV_SPEED_DN"] / 100.0
        return clip(sqrt_controller(self.tgt_alt - s.u_m, p["PSC_POSZ_P"], 2.5), -dn, up)

    def _horizontal_demand(self, s: NavState) -> tuple[float, float]:
        p = self.params
        de, dn = self.tgt_e - s.e_m, self.tgt_n - s.n_m
        d = math.hypot(de, dn)
        if d < 1e-6:
            return 0.0, 0.0
        speed = min(self._cruise_speed(), sqrt_controller(d, p["PSC_POSXY_P"], p["WPNAV_ACCEL"] / 100.0))
        if self._phase == "takeoff":
            speed = min(speed, 1.0)
        return de / d * speed, dn / d * speed

    def _yaw_demand(self, s: NavState) -> float:
        beh = int(self.params["WP_YAW_BEHAVIOR"])
        d = math.hypot(self.tgt_e - s.e_m, self.tgt_n - s.n_m)
        rtl = self._phase.startswith("rtl")
        if d > 3.0 and self._phase not in ("takeoff", "land") and (beh == 1 or (beh == 2 and not rtl)):
            self.tgt_yaw = math.atan2(self.tgt_e - s.e_m, self.tgt_n - s.n_m)
        elif beh == 3 and math.hypot(s.ve_m_s, s.vn_m_s) > 2.0:
            self.tgt_yaw = math.atan2(s.ve_m_s, s.vn_m_s)
        if self.tgt_yaw is None:
            self.tgt_yaw = s.yaw_rad
        return self.tgt_yaw

    def _control(self, s: NavState) -> tuple[float, float, float, float]:
        p = self.params
        dt = self.dt
        self.scas = True
        vx_d, vy_d = self._horizontal_demand(s)
        # slew the demand at WPNAV_ACCEL (ArduPilot shapes it too): a step in demand would
        # otherwise overshoot through the velocity integrator
        dv_max = p["WPNAV_ACCEL"] / 100.0 * dt
        vx_d = self._vx_d = self._vx_d + clip(vx_d - self._vx_d, -dv_max, dv_max)
        vy_d = self._vy_d = self._vy_d + clip(vy_d - self._vy_d, -dv_max, dv_max)
        vz_d = self._vertical_demand(s)
        yaw_d = self._yaw_demand(s)
        on_ground = s.agl_m < 0.05 and self._phase in ("takeoff", "land")
        # velocity PI -> world acceleration (integrators frozen on the ground)
        ex, ey = vx_d - s.ve_m_s, vy_d - s.vn_m_s
        if not on_ground:
            self._ivx = clip(self._ivx + ex * dt * p["PSC_VELXY_I"], -2.0, 2.0)
            self._ivy = clip(self._ivy + ey * dt * p["PSC_VELXY_I"], -2.0, 2.0)
        ax = p["PSC_VELXY_P"] * ex + self._ivx
        ay = p["PSC_VELXY_P"] * ey + self._ivy
        a_max = G * math.tan(math.radians(p["ANGLE_MAX"] / 100.0))
        a = math.hypot(ax, ay)
        if a > a_max:
            ax, ay = ax * a_max / a, ay * a_max / a
        # acceleration -> lean angles in the heading frame
        cy, sy = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
        a_fwd = ay * cy + ax * sy
        a_right = ax * cy - ay * sy
        pitch_d = -math.atan2(a_fwd, G)
        roll_d = math.atan2(a_right * math.cos(pitch_d), G)
        if on_ground:
            roll_d = pitch_d = 0.0
        # attitude P -> Euler rates -> body rates
        phidot = p["ATC_ANG_RLL_P"] * (roll_d - s.roll_rad)
        thetadot = p["ATC_ANG_PIT_P"] * (pitch_d - s.pitch_rad)
        psidot = clip(p["ATC_ANG_YAW_P"] * wrap_pi(yaw_d - s.yaw_rad), -0.6, 0.6)
        sphi, cphi = math.sin(s.roll_rad), math.cos(s.roll_rad)
        sth, cth = math.sin(s.pitch_rad), math.cos(s.pitch_rad)
        rate_p = phidot - psidot * sth
        rate_q = thetadot * cphi + psidot * sphi * cth
        rate_r = -thetadot * sphi + psidot * cphi * cth
        k = 1.0 / RATE_PER_UNIT_RAD_S
        # climb-rate PI on the collective, hover feed-forward, tilt compensation
        ez = vz_d - s.vu_m_s
        if not on_ground or ez > 0.0:
            self._ivz = clip(self._ivz + ez * dt * p["PSC_VELZ_I"], -0.3, 0.3)
        tilt = max(cphi * cth, 0.5)
        coll = (p["MOT_THST_HOVER"] + p["PSC_VELZ_P"] * ez + self._ivz) / tilt
        return (clip(rate_p * k, -1.0, 1.0), clip(rate_q * k, -1.0, 1.0), clip(rate_r * k, -1.0, 1.0),
                clip(coll, 0.0, 1.0))
