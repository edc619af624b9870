"""Plain data the planner works on: targets (a Protocol), tankers, configuration, plans.

Everything here is a frozen dataclass or a Protocol; the planner's functions never mutate
their inputs and never do I/O. Time arguments ``tau_s`` are seconds *from now* (the time the
track estimate refers to, which the caller aligns with ``now_s``); positions are ENU metres.
Headings follow the project convention: radians from north towards east (compass), as in
``models.world.DropFootprint``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from models.aircraft import G_M_S2, turn_radius_m, turn_rate_rad_s
from models.camera import footprint_radius_m

__all__ = [
    "PlannerTarget",
    "LinearGaussianTarget",
    "TankerState",
    "PlannerConfig",
    "DropPoint",
    "WaypointPlan",
    "Allocation",
    "CUT_REASONS",
    "G_M_S2",
]

#: Why a waypoint list stopped growing (``None``: not cut, e.g. a list of zero candidates).
CUT_REASONS = (None, "teb", "battery", "capacity", "escape", "no_bound", "exhausted", "reachable")


@runtime_checkable
class PlannerTarget(Protocol):
    """What the planner needs from a fire track (the estimators' ``Track`` implements it).

    ``position_cov_at`` is prediction-only (the tanker cannot sense); ``innovation_cov_at`` is
    the predicted 5x5 innovation covariance of the scout measurement ``[phi_x, phi_y, R, U,
    theta]`` used by the literal trace TEB (Eq. 21); ``speed_quantile(alpha)`` is zeta^alpha:
    ``P(|v| <= zeta^alpha) >= 1 - alpha`` under the velocity posterior.
    """

    id: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray

    def position_at(self, tau_s: float) -> np.ndarray: ...

    def position_cov_at(self, tau_s: float) -> np.ndarray: ...

    def innovation_cov_at(self, tau_s: float, scout_pose=None) -> np.ndarray: ...

    def speed_quantile(self, alpha: float) -> float: ...


def _arr(x, shape) -> np.ndarray:
    a = np.array(x, dtype=float).reshape(shape)
    a.setflags(write=False)
    return a


def _lambda_max(p: np.ndarray) -> float:
    """``max(lambda_max(p), 0)`` of a symmetric 2x2 ``p`` (its lower triangle, as ``eigvalsh``).

    A diagonal ``p`` with entries in ``(1e-100, 1e100)`` (the usual isotropic velocity prior)
    takes the larger entry without LAPACK: there ``eigvalsh`` neither rescales nor rotates and
    returns the diagonal itself, so the value is the same to the bit."""
    a, b = p[0, 0], p[1, 1]
    if p[1, 0] == 0.0 and 1e-100 < a < 1e100 and 1e-100 < b < 1e100:
        return float(b if b > a else a)
    return float(max(np.linalg.eigvalsh(p)[-1], 0.0))


@dataclass(frozen=True, eq=False)
class LinearGaussianTarget:
    """A constant-velocity Gaussian track in closed form (tests and the policy environment).

    Prediction: ``P(tau) = Ppp + tau (Ppv + Pvp) + tau^2 Pvv + q tau I``. The innovation
    covariance treats the scout as overhead at ``scout_altitude_m`` (or at ``scout_pose``)
    with the per-axis looking-angle model of PAPER_NOTES; the fire parameters (R, U, theta)
    have their own covariance ``param_cov`` growing by ``param_process_noise * tau``.
    ``speed_quantile`` is conservative: ``|mu| + sqrt(-2 ln(alpha) lambda_max(Pvv))`` because
    ``|v - mu|^2 <= lambda_max * chi2_2`` and the 2-dof chi-square quantile is ``-2 ln alpha``.
    """

    id: int
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    position_cov_m2: np.ndarray
    velocity_cov: np.ndarray
    process_noise_m2_s: float = 0.0
    pos_vel_cov: np.ndarray | None = None
    param_cov: np.ndarray | None = None
    param_process_noise: np.ndarray | None = None
    meas_noise_var: np.ndarray | None = None
    scout_altitude_m: float = 60.0
    _p1: np.ndarray = field(init=False, repr=False)
    _lam_v: float = field(init=False, repr=False)

    def __post_init__(self):
        s = object.__setattr__
        s(self, "position_m", _arr(self.position_m, (2,)))
        s(self, "velocity_m_s", _arr(self.velocity_m_s, (2,)))
        s(self, "position_cov_m2", _arr(self.position_cov_m2, (2, 2)))
        s(self, "velocity_cov", _arr(self.velocity_cov, (2, 2)))
        # the defaults are shared read-only arrays (built once, below the class)
        s(self, "pos_vel_cov", _NO_PV if self.pos_vel_cov is None else _arr(self.pos_vel_cov, (2, 2)))
        s(self, "param_cov", _PARAM_COV if self.param_cov is None else _arr(self.param_cov, (3, 3)))
        s(self, "param_process_noise", _NO_PARAM_NOISE if self.param_process_noise is None
          else _arr(self.param_process_noise, (3,)))
        s(self, "meas_noise_var", _MEAS_NOISE_VAR if self.meas_noise_var is None else _arr(self.meas_noise_var, (5,)))
        p1 = self.pos_vel_cov + self.pos_vel_cov.T + float(self.process_noise_m2_s) * np.eye(2)
        s(self, "_p1", _arr(p1, (2, 2)))
        s(self, "_lam_v", _lambda_max(self.velocity_cov))

    def position_at(self, tau_s: float) -> np.ndarray:
        return self.position_m + self.velocity_m_s * tau_s

    def position_cov_at(self, tau_s: float) -> np.ndarray:
        return self.position_cov_m2 + tau_s * self._p1 + (tau_s * tau_s) * self.velocity_cov

    def position_cov_trace_at(self, tau_s: float) -> float:
        """Fast path used by the position TEB (same value as ``trace(position_cov_at(tau))``)."""
        p0, p1, p2 = self.position_cov_m2, self._p1, self.velocity_cov
        return float(p0[0, 0] + p0[1, 1] + tau_s * (p1[0, 0] + p1[1, 1]) + tau_s * tau_s * (p2[0, 0] + p2[1, 1]))

    def innovation_cov_at(self, tau_s: float, scout_pose=None) -> np.ndarray:
        q = self.position_at(tau_s)
        if scout_pose is None:
            dx = dy = 0.0
            pz = self.scout_altitude_m
        else:
            dx, dy, pz = q[0] - scout_pose[0], q[1] - scout_pose[1], float(scout_pose[2])
        # d atan2(dx, pz) / d qx = pz / (dx^2 + pz^2): the exact per-axis looking-angle gradient.
        h = np.diag([pz / (dx * dx + pz * pz), pz / (dy * dy + pz * pz), 1.0, 1.0, 1.0])
        p = np.zeros((5, 5))
        p[:2, :2] = self.position_cov_at(tau_s)
        p[2:, 2:] = self.param_cov + tau_s * np.diag(self.param_process_noise)
        return h @ p @ h.T + np.diag(self.meas_noise_var)

    def speed_quantile(self, alpha: float) -> float:
        alpha = min(max(float(alpha), 1e-300), 1.0)
        return float(math.hypot(*self.velocity_m_s) + math.sqrt(-2.0 * math.log(alpha) * self._lam_v))


#: ``LinearGaussianTarget``'s defaults for the arguments left ``None``.
_NO_PV = _arr(np.zeros((2, 2)), (2, 2))
_PARAM_COV = _arr(np.diag([0.25, 0.25, 0.01]), (3, 3))
_NO_PARAM_NOISE = _arr(np.zeros(3), (3,))
_MEAS_NOISE_VAR = _arr([1e-4, 1e-4, 0.25, 0.25, 0.01], (5,))


@dataclass(frozen=True, eq=False)
class TankerState:
    """An airtanker as the planner sees it when it becomes available.

    ``position_m``/``heading_rad`` are where the tanker will be at ``available_at_s`` (the
    caller's job, e.g. the airbase after a reload). ``min_turn_radius_m`` holds at
    ``cruise_speed_m_s`` (give it or ``omega_max_rad_s``: ``R = v / omega``); a bank-limited
    coordinated turn has ``R ∝ v^2`` (``turn_radius_m``).
    """

    id: int
    position_m: np.ndarray
    heading_rad: float
    v_min_m_s: float
    v_max_m_s: float
    cruise_speed_m_s: float
    omega_max_rad_s: float | None = None
    min_turn_radius_m: float | None = None
    loads_remaining: int = 1
    battery_time_left_s: float = math.inf
    available_at_s: float = 0.0
    home_m: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "position_m", _arr(self.position_m, (2,)))
        # Either turn limit determines the other at cruise speed: R = v / omega.
        if self.min_turn_radius_m is None and self.omega_max_rad_s:
            object.__setattr__(self, "min_turn_radius_m", self.cruise_speed_m_s / self.omega_max_rad_s)
        if self.omega_max_rad_s is None and self.min_turn_radius_m:
            object.__setattr__(self, "omega_max_rad_s", self.cruise_speed_m_s / self.min_turn_radius_m)
        if self.home_m is not None:
            object.__setattr__(self, "home_m", _arr(self.home_m, (2,)))
        if not (0.0 <= self.v_min_m_s <= self.cruise_speed_m_s <= self.v_max_m_s and self.v_max_m_s > 0):
            raise ValueError(f"tanker {self.id}: need 0 <= v_min <= cruise <= v_max, v_max > 0")
        if not (all(map(math.isfinite, self.position_m.tolist())) and math.isfinite(self.heading_rad)):
            raise ValueError(f"tanker {self.id}: position_m and heading_rad must be finite")
        if not (self.min_turn_radius_m and self.min_turn_radius_m > 0 and self.omega_max_rad_s > 0):
            raise ValueError(f"tanker {self.id}: give a positive omega_max_rad_s or min_turn_radius_m")

    def speed_m_s(self, source: str) -> float:
        """The speed the bounds assume: ``"cruise"`` (default) or ``"max"`` (paper, Eq. 23)."""
        return self.v_max_m_s if source == "max" else self.cruise_speed_m_s

    def turn_radius_m(self, speed_m_s: float) -> float:
        return self.min_turn_radius_m * (speed_m_s / self.cruise_speed_m_s) ** 2

    @classmethod
    def from_scenario(cls, scenario, id: int, position_m, heading_rad: float, *, loads_remaining: int | None = None,
                      battery_time_left_s: float | None = None, available_at_s: float = 0.0,
                      home_m=None, turn_factor: float = 1.0) -> TankerState:
        """From ``scenario.tankers``: ``omega = g tan(bank)/v`` and ``R = v^2/(g tan(bank))`` at cruise,
        the radius times ``turn_factor`` and the rate divided by it (an autopilot's wider turns)."""
        tk = scenario.tankers
        if home_m is None:
            home_m = (scenario.site.airbase_e_m, scenario.site.airbase_n_m)
        return cls(
            id=int(id), position_m=position_m, heading_rad=float(heading_rad),
            v_min_m_s=tk.v_min_m_s, v_max_m_s=tk.v_max_m_s, cruise_speed_m_s=tk.cruise_speed_m_s,
            omega_max_rad_s=turn_rate_rad_s(tk.cruise_speed_m_s, tk.bank_max_deg) / turn_factor,
            min_turn_radius_m=turn_radius_m(tk.cruise_speed_m_s, tk.bank_max_deg) * turn_factor,
            loads_remaining=tk.capacity_drops if loads_remaining is None else int(loads_remaining),
            battery_time_left_s=tk.battery_s if battery_time_left_s is None else float(battery_time_left_s),
            available_at_s=float(available_at_s), home_m=home_m,
        )


@dataclass(frozen=True)
class PlannerConfig:
    """Everything ``build_waypoint_list`` needs besides targets and a tanker.

    ``teb_mode``: ``"position"`` (default: trace of the predicted position covariance against
    ``E = teb_radius_m^2``) or ``"trace"`` (literal Eq. 21: trace of the innovation covariance
    against ``teb_trace_threshold``). ``case``: 1 stationary, 2 moving, 3 moving + spreading.
    ``speed_source``: the tanker speed the bounds divide by (``"cruise"``; ``"max"`` = paper).
    ``reserve_return``: the battery must also cover flying home from the last point.
    ``run_in_m``: the straight the tanker flies along the planned heading right before each drop
    point (a fixed-wing autopilot needs it to be on the line at the release). Every leg is then
    a Dubins path to the run-in's start with the planned heading as a fixed final heading, plus
    the run-in; 0 = the paper's legs (Dubins to the point itself).
    ``reachable_rule``: the paper's scanning rule (Sec. V-B, Eq. 18) on top of TEB: a further
    point is admitted only inside the reachable polygon of the tanker at the point before it
    (``planner.scanning.first_unreachable``; cut reason ``"reachable"``). ``"off"`` (default:
    no check), ``"leg"`` (window dt = that leg's chord over the planning speed) or ``"step"``
    (dt = ``reachable_dt_s``).
    """

    alpha: float = 0.05
    teb_mode: str = "position"
    teb_radius_m: float = 20.0
    teb_trace_threshold: float = 1.0
    steiner_delta_m: float = 20.0
    case: int = 3
    fov_width_m: float = 84.0
    scout_speed_m_s: float = 10.0
    speed_source: str = "cruise"
    reserve_return: bool = True
    max_points: int | None = None
    run_in_m: float = 0.0
    reachable_rule: str = "off"
    reachable_dt_s: float = 10.0

    def __post_init__(self):
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha = {self.alpha} must lie in (0, 1)")
        if self.teb_mode not in ("position", "trace"):
            raise ValueError(f"teb_mode = {self.teb_mode!r} must be 'position' or 'trace'")
        if self.case not in (1, 2, 3):
            raise ValueError(f"case = {self.case!r} must be 1, 2 or 3")
        if self.speed_source not in ("cruise", "max"):
            raise ValueError(f"speed_source = {self.speed_source!r} must be 'cruise' or 'max'")
        if self.teb_radius_m <= 0 or self.teb_trace_threshold <= 0 or self.steiner_delta_m < 0:
            raise ValueError("teb_radius_m and teb_trace_threshold must be > 0, steiner_delta_m >= 0")
        if self.fov_width_m <= 0 or self.scout_speed_m_s <= 0:
            raise ValueError("fov_width_m and scout_speed_m_s must be > 0")
        if not (math.isfinite(self.run_in_m) and self.run_in_m >= 0):
            raise ValueError(f"run_in_m = {self.run_in_m} must be finite and >= 0")
        if self.reachable_rule not in ("off", "leg", "step"):
            raise ValueError(f"reachable_rule = {self.reachable_rule!r} must be 'off', 'leg' or 'step'")
        if not (math.isfinite(self.reachable_dt_s) and self.reachable_dt_s > 0):
            raise ValueError(f"reachable_dt_s = {self.reachable_dt_s} must be finite and > 0")

    @property
    def teb_threshold(self) -> float:
        """``E`` of Eq. 21 in the units of the chosen TEB mode."""
        return self.teb_radius_m ** 2 if self.teb_mode == "position" else self.teb_trace_threshold

    @classmethod
    def from_scenario(cls, scenario, **overrides) -> PlannerConfig:
        """From ``[mission]`` (including ``reachable_rule`` / ``reachable_dt_s``), ``[scouts]``
        (FOV = camera footprint width at altitude, speed) and ``[tankers] run_in_m`` (0 when the
        scenario has none).

        The trace threshold puts the drop radius into angle units for an overhead scout and
        adds the trace of the measurement noise: ``(r / alt)^2 + sum(Gamma)``, so a track whose
        innovation exceeds what the sensor itself contributes by a drop radius fails.
        """
        sc, m = scenario.scouts, scenario.mission
        fov = 2.0 * footprint_radius_m(sc.altitude_m, sc.camera_half_angle_deg)
        gamma = 2 * sc.angle_noise_rad ** 2 + sc.r_noise ** 2 + sc.u_noise ** 2 + sc.theta_noise_rad ** 2
        kw = dict(alpha=m.alpha, teb_mode=m.teb_mode, teb_radius_m=m.teb_radius_m,
                  teb_trace_threshold=(m.teb_radius_m / sc.altitude_m) ** 2 + gamma,
                  steiner_delta_m=m.steiner_delta_m, fov_width_m=fov, scout_speed_m_s=sc.max_speed_m_s,
                  run_in_m=float(getattr(scenario.tankers, "run_in_m", 0.0)),
                  reachable_rule=getattr(m, "reachable_rule", "off"),
                  reachable_dt_s=float(getattr(m, "reachable_dt_s", 10.0)))
        kw.update(overrides)
        return cls(**kw)


@dataclass(frozen=True)
class DropPoint:
    """One waypoint: where to drop, whom it serves, and by when the tanker is there (bound).

    ``(e_m, n_m)`` is where the zone's mean will be at ``expected_arrival_s``, the time a
    tanker flying the returned points and ``heading_rad``s exactly gets there (to within 5 cm
    of fire motion when the aim settled; any miss is in ``teb``). ``arrival_bound_s`` bounds
    that flight always, and the true service with probability ``(1-alpha)^n`` (the plan's
    ``guarantee``).
    """

    e_m: float
    n_m: float
    track_ids: tuple[int, ...]
    arrival_bound_s: float
    teb: float
    expected_arrival_s: float = 0.0
    heading_rad: float = 0.0

    def to_dict(self) -> dict:
        return {"e_m": self.e_m, "n_m": self.n_m, "track_ids": list(self.track_ids),
                "arrival_bound_s": self.arrival_bound_s, "teb": self.teb,
                "expected_arrival_s": self.expected_arrival_s, "heading_rad": self.heading_rad}


@dataclass(frozen=True)
class WaypointPlan:
    """A tanker's waypoint list. Times are seconds after ``now_s`` (the planning time).

    ``t_ub_s`` is ``None`` when no bound exists (and then ``points`` is empty).
    ``skipped_ids``: targets left out because their mean position or velocity was not finite.
    """

    points: tuple[DropPoint, ...]
    t_ub_s: float | None
    guarantee: float
    cut_reason: str | None
    order: tuple[int, ...]
    path_length_m: float
    tanker_id: int | None = None
    skipped_ids: tuple[int, ...] = ()

    @property
    def n_points(self) -> int:
        return len(self.points)

    def to_dict(self) -> dict:
        """JSON-ready (no NaN/inf: ``t_ub_s`` is null when there is no bound)."""
        return {"points": [p.to_dict() for p in self.points], "t_ub_s": self.t_ub_s,
                "guarantee": self.guarantee, "cut_reason": self.cut_reason, "order": list(self.order),
                "path_length_m": self.path_length_m, "n_points": self.n_points, "tanker_id": self.tanker_id,
                "skipped_ids": list(self.skipped_ids)}


@dataclass(frozen=True)
class Allocation:
    """Which tanker got the task (``None``: nobody could serve even the first point)."""

    tanker_id: int | None
    plan: WaypointPlan | None
    tried: tuple[tuple[int, str], ...]

    def to_dict(self) -> dict:
        return {"tanker_id": self.tanker_id, "plan": None if self.plan is None else self.plan.to_dict(),
                "tried": [list(t) for t in self.tried]}
