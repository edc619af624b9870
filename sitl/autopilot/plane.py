"""Onboard autopilot of the C130 airtanker: ArduPlane-like modes, L1 lateral guidance and a
TECS-lite altitude/speed hold.

* Lateral: L1 guidance (:func:`~sitl.autopilot.guidance.l1_lateral_accel`) along the leg
  from the previous waypoint; loiter circles by pure pursuit of a carrot on the circle one L1
  chord ahead (on the circle this gives exactly the centripetal ``V^2 / R``). The lateral
  acceleration becomes a bank demand ``atan(a / g)`` capped at ``min(LIM_ROLL_CD, bank_max)``;
  a roll-rate loop moves the ailerons and a yaw damper with sideslip feedback the rudder.
* Longitudinal (TECS-lite): pitch flies the flight-path angle ``asin(hdot_demand / V)``
  (elevator PI on the path-angle error with pitch-rate damping); throttle holds the airspeed
  with a climb feed-forward, i.e. throttle supplies the total energy rate and pitch splits it.
  Full TECS (coupled energy/balance loops, underspeed priority) is not needed for a heavy
  transport that stays near cruise; below ``ARSPD_FBW_MIN`` the climb demand is cut instead.

Mission semantics follow ArduPlane: item 0 = home (the airbase); a waypoint is reached
inside its acceptance radius (param2, else ``WP_RADIUS``) or when the leg's finish line is
crossed; DO items run in sequence; at mission end the plane switches to RTL (ArduPlane's
``exit_mission_callback``). ``MAV_CMD_DO_SET_SERVO(DROP_SERVO_CHANNEL, pwm >=
DROP_SERVO_PWM_RELEASE)`` releases one retardant load (the vehicle applies the mass change
and emits the footprint). Deviations: no take-off or landing (the tanker lives in the air,
see docs/FLIGHT.md), so ``NAV_TAKEOFF`` only sets the altitude and ``NAV_LAND`` turns into
RTL; RTL circles the airbase and, after ``reload_time_s`` there, reloads (a landing,
reload and take-off abstracted into a wait).
"""

from __future__ import annotations

import math

from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE, MavResult, MissionItem, PlaneMode
from models.geo import LocalFrame

from .guidance import G, MavCmd, MissionSequencer, NavState, clip, decode_item_position, l1_lateral_accel, wrap_pi

__all__ = ["PlaneAutopilot", "PLANE_DEFAULT_PARAMS", "PLANE_PARAM_RANGES"]

PLANE_DEFAULT_PARAMS: dict[str, float] = {
    "SYSID_THISMAV": 1.0,
    "AIRSPEED_CRUISE": 60.0,  # m/s (ArduPlane 4.5+ name)
    "TRIM_ARSPD_CM": 6000.0,  # cm/s (older name, kept in step with AIRSPEED_CRUISE)
    "ARSPD_FBW_MIN": 50.0,  # m/s
    "ARSPD_FBW_MAX": 75.0,  # m/s
    "LIM_ROLL_CD": 3500.0,  # cdeg
    "LIM_PITCH_MAX": 1500.0,  # cdeg
    "LIM_PITCH_MIN": -1500.0,  # cdeg
    "WP_RADIUS": 30.0,  # m (the finish-line test catches a wider miss)
    "WP_LOITER_RAD": 600.0,  # m (a C130 at 60 m/s and 35 deg bank needs >= 525 m)
    "ALT_HOLD_RTL": 12000.0,  # cm above home; -1 = keep the current altitude
    "L1_PERIOD": 50.0,  # s (ArduPlane 17: L1 must exceed the turn radius, ~550 m for a C130 here)
    "L1_DAMPING": 0.75,
    "TECS_CLMB_MAX": 5.0,  # m/s
    "TECS_SINK_MAX": 5.0,  # m/s
    "TRIM_THROTTLE": 50.0,  # %
    "THR_MAX": 100.0,  # %
    "THR_MIN": 0.0,  # %
    "BATT_CAPACITY": 100000.0,  # mAh of the notional fuel "battery"
}

#: Accepted ranges (ArduPlane's where it documents them).
PLANE_PARAM_RANGES: dict[str, tuple[float, float]] = {
    "SYSID_THISMAV": (1, 255), "AIRSPEED_CRUISE": (5, 100), "TRIM_ARSPD_CM": (500, 10000),
    "ARSPD_FBW_MIN": (5, 100), "ARSPD_FBW_MAX": (5, 100), "LIM_ROLL_CD": (500, 6000), "LIM_PITCH_MAX": (0, 4500),
    "LIM_PITCH_MIN": (-4500, 0), "WP_RADIUS": (1, 32767), "WP_LOITER_RAD": (50, 32767), "ALT_HOLD_RTL": (-1, 1e6),
    "L1_PERIOD": (1, 120), "L1_DAMPING": (0.6, 1.0), "TECS_CLMB_MAX": (0.1, 20), "TECS_SINK_MAX": (0.1, 20),
    "TRIM_THROTTLE": (0, 100), "THR_MAX": (0, 100), "THR_MIN": (0, 100), "BATT_CAPACITY": (0, 1e7),
}

_LANDED, _IN_AIR = 1, 2

#: Loop gains for the JSBSim C130 (tuned on altitude steps and loiter entries).
_K = {"gamma_p": 0.5, "gamma_i": 0.3, "theta_p": 10.0, "theta_i": 0.3, "q_d": 4.0,
      "roll_p": 1.5, "roll_i": 1.5, "roll_rate": 25.0, "roll_rate_max": 0.17}
_MODES = frozenset({PlaneMode.AUTO, PlaneMode.RTL, PlaneMode.LOITER, PlaneMode.CIRCLE, PlaneMode.GUIDED,
                    PlaneMode.FBWA})


class PlaneAutopilot(MissionSequencer):
    """``update(s)`` -> ``(aileron, elevator, rudder, throttle)`` normalised commands; drop
    requests appear in ``pending_drops`` for the vehicle to execute."""

    def __init__(self, frame: LocalFrame, rate_hz: float, home_enu: tuple[float, float],
                 params: dict[str, float] | None = None):
        super().__init__(frame)
        self.dt = 1.0 / rate_hz
        self.params = dict(PLANE_DEFAULT_PARAMS)
        if params:
            self.params.update(params)
        self.home = home_enu
        self.mode = PlaneMode.LOITER
        self.armed = True
        self.landed_state = _IN_AIR
        self.crashed = False
        self._s = NavState()
        # lateral target: a leg (prev -> wp) or a loiter circle
        self.leg_from = (0.0, 0.0)
        self.wp = home_enu
        self.loiter_center: tuple[float, float] | None = home_enu
        self.loiter_radius = self.params["WP_LOITER_RAD"]
        self.loiter_dir = 1.0  # +1 clockwise (seen from above), -1 counter-clockwise
        self.tgt_alt = 120.0
        self.tgt_speed: float | None = None
        self.pending_drops = 0
        self._nav_cmd = 0
        self._nav_radius = 60.0
        self._last_wp: tuple[float, float] | None = None  # previous mission waypoint (start of the leg)
        self._loiter_since: float | None = None
        self._loiter_seconds = 0.0
        self._guided_target: tuple[float, float] | None = None
        self._i_gamma = 0.0
        self._i_speed = 0.0
        self._i_roll = 0.0
        self._i_theta = 0.0
        self._alpha_trim = 0.1
        self.pitch_demand_rad = 0.0
        self.out = (0.0, 0.0, 0.0, 0.5)

    # ------------------------------------------------------------------ commands
    def set_param(self, name: str, value: float) -> bool:
        """False for an unknown name or a value outside ``PLANE_PARAM_RANGES``."""
        lo, hi = PLANE_PARAM_RANGES.get(name, (None, None))
        if name not in self.params or lo is None or not lo <= value <= hi:
            return False
        self.params[name] = float(value)
        if name == "AIRSPEED_CRUISE":
            self.params["TRIM_ARSPD_CM"] = value * 100.0
        elif name == "TRIM_ARSPD_CM":
            self.params["AIRSPEED_CRUISE"] = value / 100.0
        return True

    def arm(self, arm: bool, force: bool = False) -> int:
        if arm:
            return MavResult.FAILED if self.crashed else MavResult.ACCEPTED
        if not force:
            self.say("Disarm: flying", 3)
            return MavResult.FAILED
        self.armed = False
        self.say("Disarmed in flight", 2)
        return MavResult.ACCEPTED

    def set_mode(self, mode: int) -> int:
        if mode not in _MODES:
            return MavResult.UNSUPPORTED
        if mode == self.mode:
            return MavResult.ACCEPTED  # ArduPilot: re-selecting the current mode changes nothing
        s = self._s
        prev = self.mode
        if prev == PlaneMode.AUTO and mode != PlaneMode.AUTO:
            self.mission_stop()
        self.mode = mode
        if mode == PlaneMode.AUTO:
            if not self.mission_start():
                self.mode = prev
                self._resume_loiter(prev)
                return MavResult.FAILED
        elif mode == PlaneMode.RTL:
            self._start_rtl()
        elif mode in (PlaneMode.LOITER, PlaneMode.CIRCLE):
            self._loiter_at(s.e_m, s.n_m, self.params["WP_LOITER_RAD"])
            self.tgt_alt = s.u_m
        elif mode == PlaneMode.GUIDED:
            self._loiter_at(s.e_m, s.n_m, self.params["WP_LOITER_RAD"])
        elif mode == PlaneMode.FBWA:
            self.loiter_center = None
            self.leg_from = (s.e_m, s.n_m)
            hdg = s.yaw_rad
            self.wp = (s.e_m + 1e6 * math.sin(hdg), s.n_m + 1e6 * math.cos(hdg))
        return MavResult.ACCEPTED

    def _resume_loiter(self, mode: int) -> None:
        if mode == PlaneMode.RTL:
            self._start_rtl()

    def takeoff(self, alt_m: float) -> int:
        return MavResult.DENIED  # airborne for its whole life (see module docstring)

    def goto(self, e_m: float, n_m: float, alt_m: float) -> int:
        if self.mode != PlaneMode.GUIDED:
            return MavResult.FAILED
        if not all(math.isfinite(v) for v in (e_m, n_m, alt_m)):
            return MavResult.DENIED
        s = self._s
        self._guided_target = (e_m, n_m)
        self.leg_from = (s.e_m, s.n_m)
        self.wp = (e_m, n_m)
        self.loiter_center = None
        self.tgt_alt = max(alt_m, 30.0)
        return MavResult.ACCEPTED

    def set_speed(self, speed_m_s: float) -> int:
        p = self.params
        if not math.isfinite(speed_m_s) or speed_m_s <= 0.0:
            return MavResult.DENIED
        self.tgt_speed = clip(speed_m_s, p["ARSPD_FBW_MIN"], p["ARSPD_FBW_MAX"])
        return MavResult.ACCEPTED

    # ------------------------------------------------------------------ navigation set-up
    def _loiter_at(self, e: float, n: float, radius: float, direction: float = 1.0) -> None:
        self.loiter_center = (e, n)
        self.loiter_radius = max(abs(radius), 50.0)
        self.loiter_dir = direction

    def _start_rtl(self) -> None:
        s = self._s
        alt_cm = self.params["ALT_HOLD_RTL"]
        self.tgt_alt = s.u_m if alt_cm < 0 else alt_cm / 100.0
        self._loiter_at(self.home[0], self.home[1], self.params["WP_LOITER_RAD"])

    def _start_nav(self, seq: int, item: MissionItem) -> None:
        s = self._s
        tgt = decode_item_position(item, self.frame)
        e = s.e_m if tgt.e_m is None else tgt.e_m
        n = s.n_m if tgt.n_m is None else tgt.n_m
        if tgt.alt_m is not None:
            self.tgt_alt = max(tgt.alt_m, 30.0)
        cmd = item.command
        self._nav_cmd = cmd
        self._loiter_since = None
        if cmd == MavCmd.NAV_TAKEOFF:
            self.say("Takeoff: already airborne")
            self.nav_done()
        elif cmd in (MavCmd.NAV_RETURN_TO_LAUNCH, MavCmd.NAV_LAND):
            if cmd == MavCmd.NAV_LAND:
                self.say("Land not supported: RTL", 4)
            self.mission_stop()
            self.mode = PlaneMode.RTL
            self._start_rtl()
        elif cmd == MavCmd.NAV_WAYPOINT:
            # a leg starts at the previous waypoint; the first one (or one after a loiter) here
            self.leg_from = self._last_wp if self._last_wp is not None else (s.e_m, s.n_m)
            self.wp = self._last_wp = (e, n)
            self.loiter_center = None
            self._nav_radius = item.param2 if item.param2 > 0.0 else self.params["WP_RADIUS"]
        else:  # LOITER_UNLIM, LOITER_TIME, LOITER_TURNS
            self._last_wp = None
            radius = item.param3 if item.param3 != 0.0 else self.params["WP_LOITER_RAD"]
            self._loiter_at(e, n, radius, -1.0 if radius < 0 else 1.0)
            if cmd == MavCmd.NAV_LOITER_TIME:
                self._loiter_seconds = max(item.param1, 0.0)
            elif cmd == MavCmd.NAV_LOITER_TURNS:
                v = self.tgt_speed or self.params["AIRSPEED_CRUISE"]
                self._loiter_seconds = max(item.param1, 0.0) * 2 * math.pi * self.loiter_radius / v
            else:
                self._loiter_seconds = math.inf

    def mission_start(self) -> bool:
        self._last_wp = None
        return super().mission_start()

    def _run_do(self, seq: int, item: MissionItem) -> None:
        if item.command == MavCmd.DO_SET_SERVO:
            if int(item.param1) == DROP_SERVO_CHANNEL and item.param2 >= DROP_SERVO_PWM_RELEASE:
                self.pending_drops += 1
        elif item.command == MavCmd.DO_CHANGE_SPEED and item.param2 > 0.0:
            self.set_speed(item.param2)

    def do_set_servo(self, channel: int, pwm: float) -> int:
        """COMMAND_LONG DO_SET_SERVO outside a mission: the same release rule."""
        if int(channel) == DROP_SERVO_CHANNEL and pwm >= DROP_SERVO_PWM_RELEASE:
            self.pending_drops += 1
        return MavResult.ACCEPTED

    def _mission_complete(self) -> None:
        self.say("Mission complete, changing mode to RTL")
        self.mode = PlaneMode.RTL
        self._start_rtl()

    def _verify_nav(self, s: NavState) -> None:
        cmd = self._nav_cmd
        if cmd == MavCmd.NAV_WAYPOINT:
            we, wn = self.wp
            fe, fn = self.leg_from
            d = math.hypot(we - s.e_m, wn - s.n_m)
            le, ln = we - fe, wn - fn
            leg = math.hypot(le, ln)
            passed = leg > 1.0 and ((s.e_m - we) * le + (s.n_m - wn) * ln) > 0.0  # beyond the finish line
            if d <= self._nav_radius or passed:
                self.nav_done()
        elif cmd in (MavCmd.NAV_LOITER_TIME, MavCmd.NAV_LOITER_TURNS):
            if self._loiter_since is None and self._on_circle(s):
                self._loiter_since = s.t_s
            if self._loiter_since is not None and s.t_s - self._loiter_since >= self._loiter_seconds:
                self.nav_done()

    def _on_circle(self, s: NavState) -> bool:
        if self.loiter_center is None:
            return False
        ce, cn = self.loiter_center
        return abs(math.hypot(s.e_m - ce, s.n_m - cn) - self.loiter_radius) < 0.2 * self.loiter_radius + 20.0

    # ------------------------------------------------------------------ the loop
    def update(self, s: NavState) -> tuple[float, float, float, float]:
        self._s = s
        self.t_s = s.t_s
        if not self.armed:
            self.out = (0.0, 0.0, 0.0, 0.0)
            return self.out
        if self.mode == PlaneMode.GUIDED and self._guided_target is not None and self.loiter_center is None:
            ge, gn = self._guided_target
            if math.hypot(ge - s.e_m, gn - s.n_m) < self.params["WP_LOITER_RAD"]:
                self._loiter_at(ge, gn, self.params["WP_LOITER_RAD"])
        if self.mode == PlaneMode.AUTO and self._active:
            self._verify_nav(s)
        a_lat = self._lateral_accel(s)
        self.out = self._control(s, a_lat)
        return self.out

    def l1_distance(self, v_m_s: float) -> float:
        p = self.params
        return max(p["L1_PERIOD"] * p["L1_DAMPING"] * v_m_s / math.pi, 50.0)

    def _lateral_accel(self, s: NavState) -> float:
        v = max(math.hypot(s.ve_m_s, s.vn_m_s), 1.0)
        l1 = self.l1_distance(v)
        if self.loiter_center is None:
            return l1_lateral_accel(s.e_m, s.n_m, s.ve_m_s, s.vn_m_s, *self.leg_from, *self.wp, l1)
        ce, cn = self.loiter_center
        r = self.loiter_radius
        de, dn = s.e_m - ce, s.n_m - cn
        dist = math.hypot(de, dn)
        if dist > r + l1:  # far outside: head for the circle's tangent point
            ang = math.atan2(de, dn) + self.loiter_dir * math.acos(clip(r / dist, -1.0, 1.0))
        else:  # on or near the circle: a carrot one L1 chord ahead of our projection
            ang = math.atan2(de, dn) + self.loiter_dir * 2.0 * math.asin(clip(l1 / (2.0 * r), 0.0, 1.0))
        te, tn = ce + r * math.sin(ang) - s.e_m, cn + r * math.cos(ang) - s.n_m
        eta = clip(wrap_pi(math.atan2(te, tn) - math.atan2(s.ve_m_s, s.vn_m_s)), -math.pi / 2, math.pi / 2)
        return 2.0 * v * v * math.sin(eta) / max(math.hypot(te, tn), 1.0)

    def _control(self, s: NavState, a_lat: float) -> tuple[float, float, float, float]:
        p = self.params
        dt = self.dt
        v = max(s.airspeed_m_s, 1.0)
        # lateral: bank demand -> roll-rate loop -> aileron; turn coordination + sideslip -> rudder
        # (C130 in JSBSim: +aileron rolls right; +rudder yaws left, so both rudder terms are negative)
        bank_max = math.radians(p["LIM_ROLL_CD"] / 100.0)
        phi_d = clip(math.atan2(a_lat, G), -bank_max, bank_max)
        e_phi = phi_d - s.roll_rad
        rate_d = clip(_K["roll_p"] * e_phi, -_K["roll_rate_max"], _K["roll_rate_max"])
        if abs(e_phi) < 0.1:  # integrate near the target only: no wind-up during a roll-in
            self._i_roll = clip(self._i_roll + _K["roll_i"] * e_phi * dt, -0.3, 0.3)
        aileron = clip(_K["roll_rate"] * (rate_d - s.p_rad_s) + self._i_roll, -1.0, 1.0)
        r_coord = G * math.tan(s.roll_rad) / v * math.cos(s.pitch_rad)
        rudder = clip(-6.0 * (r_coord - s.r_rad_s) - 3.0 * s.beta_rad, -1.0, 1.0)
        # longitudinal: path angle -> pitch attitude -> elevator (negative = nose up on the C130)
        hdot_d = clip(0.2 * (self.tgt_alt - s.u_m), -p["TECS_SINK_MAX"], p["TECS_CLMB_MAX"])
        v_d = self.tgt_speed or p["AIRSPEED_CRUISE"]
        if v < p["ARSPD_FBW_MIN"]:
            hdot_d = min(hdot_d, -0.5 * (p["ARSPD_FBW_MIN"] - v))
        gamma_d = math.asin(clip(hdot_d / v, -0.5, 0.5))
        gamma = math.asin(clip(s.vu_m_s / v, -0.9, 0.9))
        eg = gamma_d - gamma
        self._i_gamma = clip(self._i_gamma + _K["gamma_i"] * eg * dt, -0.15, 0.15)
        # pitch = path angle + angle of attack; alpha low-passed (10 s) so it acts as a trim
        # estimate, not as feedback (raw alpha rises as the nose comes up: a runaway loop)
        # (kept as the wings-level value; a bank needs 1 / cos(roll) times the lift)
        cphi = max(math.cos(s.roll_rad), 0.5)
        self._alpha_trim += min(1.0, dt / 10.0) * (s.alpha_rad * cphi - self._alpha_trim)
        theta_d = gamma_d + self._alpha_trim / cphi + _K["gamma_p"] * eg + self._i_gamma
        theta_d = clip(theta_d, math.radians(p["LIM_PITCH_MIN"] / 100.0), math.radians(p["LIM_PITCH_MAX"] / 100.0))
        self.pitch_demand_rad = theta_d  # kept for inspection
        e_th = theta_d - s.pitch_rad
        self._i_theta = clip(self._i_theta + _K["theta_i"] * e_th * dt, -0.5, 0.5)
        elevator = clip(-(_K["theta_p"] * e_th + self._i_theta) + _K["q_d"] * s.q_rad_s, -1.0, 1.0)
        ev = v_d - v
        self._i_speed = clip(self._i_speed + 0.02 * ev * dt, -0.5, 0.5)
        thr_trim = p["TRIM_THROTTLE"] / 100.0
        throttle = thr_trim + 0.08 * ev + self._i_speed + 0.05 * hdot_d
        throttle = clip(throttle, p["THR_MIN"] / 100.0, p["THR_MAX"] / 100.0)
        return aileron, elevator, rudder, throttle
