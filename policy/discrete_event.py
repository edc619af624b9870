"""The MA-POSMDP as a discrete-event, continuous-time simulation (paper Sec. IV-A/B, Alg. 1).

`FirefightCore` is the plain world-facing class; `policy.env.FirefightAEC` is the thin
PettingZoo adapter over it (PettingZoo's pursuit_base/pursuit split). Ground truth is
`models.world.FireWorld`; nothing here re-implements fire physics.

Time advances from event to event. An *event* is a perception agent (scout) becoming idle; the
policy is then asked for that scout's next action. Internal events (end of an observation, a
retardant drop) are processed in time order in between. Actions:

* explore: follow this scout's share of the sweep (`policy.coverage`) until its FOV shows at least
  one unknown fire (the paper's "exploration adds at most one new target", generalised to all
  fires seen at that step) or ``explore_max_s`` elapses;
* exploit fire j (re-exploiting allowed): fly to its predicted position, observe for
  ``observe_time_s`` (analytic estimator model, below), give the fire to the tanker with the
  smallest T_UB (`policy.durations`), which drops retardant on the predicted position at its
  true intercept time (a real `FireWorld.apply_drop`: the outcome is stochastic, the fire may
  survive); the scout supervises and becomes idle at the bound ``t_obs + T_UB`` (>= the drop).

Observation ("observe" step), an analytic model instead of running the EKF per decision, to keep
training fast: N = observe_time * obs_rate overhead looking-angle measurements with std
``sigma_phi`` at altitude h give per-axis position std ``h sigma_phi / sqrt(N)`` (the EKF's
posterior for an overhead target, where d(phi)/dx = 1/h) and a velocity std from the
least-squares slope of N equally spaced positions, ``h sigma_phi sqrt(12 / (N (N^2 - 1))) / dt``.
A single sweep glance (N = 1) gives the position only (velocity std ``initial_speed_std_m_s``).
Between observations a track's std grows as ``sqrt(sp^2 + (sv tau)^2 + q tau)``.
Estimates are drawn once from these covariances (truth + noise) and then propagated with the
estimated velocity, so drops can miss. Data association is perfect (the env knows which spot a
track belongs to); burn-outs remove the track (the tracker's track death).

Reward: `models.reward` (the one definition, shared with the mission summary and
mission.analyze), fed the world's events as they happen: an impulse when retardant puts a spot
out, worth its share of 100 (initial intensity over the sum of the initial spots' intensities). A
spot created by spotting takes ``f / (1 + f)`` of its parent's remaining share
(f = spotting_intensity_fraction), so the undiscounted total is exactly 100 when the team puts
every spot out; natural burn-out earns nothing.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from models.reward import RewardLedger, discounted_sum, from_world_event
from models.world import DropFootprint, FireWorld
from planner.bounds import intercept_time
from planner.dubins import dubins_to_point
from planner.types import LinearGaussianTarget, PlannerConfig

from .coverage import coverage_path, split_path
from .dispatch import (
    DEFAULT_DURING_SERVICE,
    ROLL_REVERSAL_S,
    check_during_service,
    dispatch,
    known_fire,
    max_tanker_wait_s,
    planning_tanker,
    staging_point,
)
from .durations import TeamModel, _start, choose_tanker
from .encoding import KnownFire, MapSpec, ObservationInput, TankerInfo

__all__ = ["EnvConfig", "LEGACY_ENV", "FirefightCore", "EpisodeMetrics"]

_DROP, _OBSERVED, _IDLE = 0, 1, 2


@dataclass(frozen=True)
class EnvConfig:
    explore_max_s: float = 100.0  # an explore action ends after this long even if nothing was found
    obs_rate_hz: float = 1.0  # looking-angle measurements per second while observing
    initial_speed_std_m_s: float = 0.1  # velocity prior of a track seen only in one glance
    # "planner": tankers are dispatched through ``policy.dispatch`` (planner.allocate ->
    # build_waypoint_list), as the ground station does; "point_mass": the v1 environment (one
    # target, Case-2 point-mass intercept from the tanker's last drop point; paper_v1 checkpoints).
    dispatch: str = "planner"
    # "explore": the scout is free again once it has handed the fire over (paper Sec. V-B: it
    # explores while the tanker serves); "hold": it supervises until the plan's T_UB and observes
    # the fire once more (the v1 environment; the ground station's `--during-service hold`).
    during_service: str = DEFAULT_DURING_SERVICE  # policy.dispatch: shared with the ground station

    def __post_init__(self):
        if self.dispatch not in ("planner", "point_mass"):
            raise ValueError(f"dispatch = {self.dispatch!r} must be 'planner' or 'point_mass'")
        check_during_service(self.during_service)


#: The environment of the paper_v1 results (before issue 14).
LEGACY_ENV = EnvConfig(dispatch="point_mass", during_service="hold")


@dataclass
class _Track:
    track_id: int
    spot_id: int
    e: float
    n: float
    ve: float
    vn: float
    t_obs: float
    pos_std0: float
    vel_std: float
    intensity: float
    found_by: int
    exploited: int = 0
    pending: int = 0


@dataclass
class _Tanker:
    """Where and when the tanker can start its next sortie (planner mode: at its staging point)."""

    e: float
    n: float
    free_at: float
    loads: int
    heading: float = 0.0
    launched_at: float = 0.0  # take-off after its last reload (the battery counts from there)


@dataclass(frozen=True)
class EpisodeMetrics:
    discounted_reward: float
    total_reward: float
    t_find_all_s: float
    t_extinguish_all_s: float
    found_all: bool
    extinguished_all: bool
    n_decisions: int
    n_drops: int
    t_end_s: float


class FirefightCore:
    """One episode at a time: ``reset(seed)``, then ``observation_input()`` / ``step(a)``."""

    def __init__(self, scenario, config: EnvConfig | None = None):
        self.sc = scenario
        self.cfg = config or EnvConfig()
        self.team = TeamModel.from_scenario(scenario)
        self.mapspec = MapSpec.from_scenario(scenario)
        self.n_scouts = scenario.scouts.count
        self.gamma = scenario.mission.gamma_per_s
        self.max_t = scenario.mission.max_sim_time_s
        s = scenario.scouts
        self.fov = s.fov_cells
        path = coverage_path(scenario.mission.exploration_pattern, scenario.map.width_cells,
                             scenario.map.height_cells, s.fov_cells)
        self.chunks = split_path(path, max(self.n_scouts, 1), scenario.map.cell_size_m)
        self._sweep_xy = [ch.xy2.tolist() for ch in self.chunks]  # the same points as floats, for scalar maths
        # sweep points an explore action can reach within explore_max_s (plus the partial and the next)
        self._explore_k = int(self.cfg.explore_max_s * self.team.scout_speed_m_s / scenario.map.cell_size_m) + 2
        self.sigma_m = s.altitude_m * s.angle_noise_rad  # one looking-angle measurement, in metres
        n_obs = max(int(s.observe_time_s * self.cfg.obs_rate_hz), 1)
        self.obs_pos_std = self.sigma_m / math.sqrt(n_obs)
        dt = 1.0 / self.cfg.obs_rate_hz
        self.obs_vel_std = (self.sigma_m * math.sqrt(12.0 / (n_obs * (n_obs**2 - 1))) / dt
                            if n_obs > 1 else self.cfg.initial_speed_std_m_s)
        self.q_pos = scenario.estimator.q_pos_m2_s
        self._cell_hi = np.array([scenario.map.width_cells - 1, scenario.map.height_cells - 1], dtype=np.int64)
        self._sweep_cells = [self._cells(ch.xy2) for ch in self.chunks]  # where each sweep point's FOV is
        self.world: FireWorld | None = None
        self.pcfg = PlannerConfig.from_scenario(scenario)
        self.planner_mode = self.cfg.dispatch == "planner"
        nt = scenario.tankers.count
        self.staging = [staging_point(scenario, k, nt) for k in range(nt)]
        self.max_wait_s = max_tanker_wait_s(scenario)
        self.plan_log: list[dict] = []  # planner mode: one entry per dispatch (for the calibration report)

    # ------------------------------------------------------------------ episode set-up
    def reset(self, seed: int) -> None:
        sc = self.sc
        self.seed = int(seed)
        self.world = FireWorld(sc, seed=self.seed)
        self.rng = np.random.default_rng([self.seed, 7_001])
        self.t = 0.0
        self._ev_n = 0
        self.tracks: dict[int, _Track] = {}
        self._by_spot: dict[int, int] = {}
        self._next_track = 0
        home = sc.scouts.home_offsets_m
        self.scout_pos = [tuple(map(float, home[i])) if i < len(home) else (0.0, 0.0)
                          for i in range(self.n_scouts)]
        self.ptr = [0] * self.n_scouts
        if self.planner_mode:  # take off from the airbase and fly to the staging point, as the mission does
            self.tankers = [self._at_staging(k, 0.0, sc.site.airbase_e_m, sc.site.airbase_n_m)
                            for k in range(sc.tankers.count)]
        else:
            self.tankers = [_Tanker(sc.site.airbase_e_m, sc.site.airbase_n_m, 0.0, sc.tankers.capacity_drops)
                            for _ in range(sc.tankers.count)]
        self.plan_log = []
        self._exploit_start = [(0.0, 0.0)] * self.n_scouts
        self._heap: list = []
        self._seq = 0
        self.initial_ids = set(self.world.alive_ids())
        self.ledger = RewardLedger(sc.fire.spotting_intensity_fraction)  # the reward: models.reward
        self.found_t: dict[int, float] = {}
        self.reward_log: list[tuple[float, float]] = []
        self.reward_scout: list[int] = []  # per reward_log entry: the scout whose exploit made the drop
        self._drop_scout = -1
        self.n_decisions = 0
        self.n_drops = 0
        self.done = False
        self.terminated = False
        self.truncated = False
        self.t_all_out = math.inf
        self.current: int | None = None
        for i in range(self.n_scouts):
            self._push(0.0, _IDLE, (i, None, -1))
        self._run()

    def _push(self, t: float, kind: int, payload) -> None:
        heapq.heappush(self._heap, (t, kind, self._seq, payload))
        self._seq += 1

    # ------------------------------------------------------------------ knowledge
    def _track_state(self, tr: _Track, t: float) -> tuple[float, float, float]:
        tau = max(t - tr.t_obs, 0.0)
        std = math.sqrt(tr.pos_std0**2 + (tr.vel_std * tau) ** 2 + self.q_pos * tau)
        return tr.e + tr.ve * tau, tr.n + tr.vn * tau, std

    def known_fires(self, t: float | None = None) -> tuple[KnownFire, ...]:
        t = self.t if t is None else t
        out = []
        for tid in sorted(self.tracks):  # the same row builder as the ground station (policy.dispatch)
            tr = self.tracks[tid]
            e, n, std = self._track_state(tr, t)
            out.append(known_fire(tid, e, n, tr.ve, tr.vn, tr.intensity, std, tr.vel_std, exploited_count=tr.exploited,
                                  being_serviced=tr.pending > 0, found_by=tr.found_by))
        return tuple(out)

    def tanker_infos(self) -> tuple[TankerInfo, ...]:
        if not self.planner_mode:
            return tuple(TankerInfo(tk.e, tk.n, tk.free_at, tk.loads) for tk in self.tankers)
        bat, t, lead = self.sc.tankers.battery_s, self.t, self._lead_s
        starts = [max(tk.free_at, t) + lead for tk in self.tankers]
        return tuple(TankerInfo(tk.e, tk.n, s, tk.loads, tk.heading, bat - (s - tk.launched_at))
                     for tk, s in zip(self.tankers, starts))

    def observation_input(self, agent: int | None = None) -> ObservationInput:
        i = self.current if agent is None else agent
        ch = self.chunks[i]
        (x, y), (sx, sy) = self._sweep_xy[i][self.ptr[i]], self.scout_pos[i]
        return ObservationInput(
            t_s=self.t, map=self.mapspec, fires=self.known_fires(),
            scouts_e_n=tuple(self.scout_pos),
            tankers=self.tanker_infos(),
            agent_index=i, explore_progress=self.ptr[i] / ch.m,
            explore_return_s=math.hypot(x - sx, y - sy) / self.team.scout_speed_m_s,
        )

    def _observe(self, spot_id: int, t: float, who: int, pos_std: float, vel_std: float | None) -> None:
        """Create or refresh the track of a live spot from one (analytic) observation."""
        sp = self.world.spot(spot_id)
        tid = self._by_spot.get(spot_id)
        noise = self.rng.normal(0.0, 1.0, 4)
        if tid is None:
            tid = self._next_track
            self._next_track += 1
            self._by_spot[spot_id] = tid
            sv = self.cfg.initial_speed_std_m_s
            self.tracks[tid] = _Track(tid, spot_id, 0.0, 0.0, 0.0, 0.0, t, pos_std, sv, 0.0, who)
            if spot_id not in self.found_t:
                self.found_t[spot_id] = t
        tr = self.tracks[tid]
        tr.e, tr.n = sp.x_m + pos_std * noise[0], sp.y_m + pos_std * noise[1]
        if vel_std is not None:
            tr.ve, tr.vn, tr.vel_std = sp.vx_m_s + vel_std * noise[2], sp.vy_m_s + vel_std * noise[3], vel_std
        tr.t_obs, tr.pos_std0, tr.intensity = t, pos_std, sp.intensity_kw_m

    # ------------------------------------------------------------------ world bookkeeping
    def _advance_world(self, t: float) -> None:
        self.world.advance_to(t)
        self._scan_world_events()

    def _scan_world_events(self) -> None:
        evs = self.world.events
        for ev in evs[self._ev_n:]:
            imp = self.ledger.feed(from_world_event(ev))
            if imp is not None:
                self.reward_log.append((imp.t_s, imp.reward))
                self.reward_scout.append(self._drop_scout)
            if ev.kind == "out":
                if ev.spot_id in self.initial_ids and ev.spot_id not in self.found_t:
                    self.found_t[ev.spot_id] = ev.t_s  # gone before anyone saw it: nothing left to find
                tid = self._by_spot.pop(ev.spot_id, None)
                if tid is not None:
                    self.tracks.pop(tid, None)
        self._ev_n = len(evs)
        if self.world.all_out() and not math.isfinite(self.t_all_out):
            self.t_all_out = self.world.t_s

    # ------------------------------------------------------------------ the event loop
    def _run(self) -> None:
        """Process events until a scout is idle (``self.current``) or the episode ends."""
        self.current = None
        while self._heap:
            t, kind, _, payload = self._heap[0]
            if t > self.max_t:
                break
            heapq.heappop(self._heap)
            self._advance_world(t)
            self.t = t
            if math.isfinite(self.t_all_out):
                self._finish(terminated=True)
                return
            if kind == _DROP:
                self._do_drop(*payload)
            elif kind == _OBSERVED:
                self._do_observed(t, *payload)
            else:
                i, seen, refresh = payload
                if seen:
                    alive = set(self.world.alive_ids())
                    for sid in seen:
                        if sid in alive and sid not in self._by_spot:
                            self._observe(sid, t, i, self.sigma_m, None)
                tr = self.tracks.get(refresh)
                if tr is not None:  # the supervising scout sees whether the fire survived the drop
                    self._observe(tr.spot_id, t, i, self.obs_pos_std, self.obs_vel_std)
                self.current = i
                return
            if math.isfinite(self.t_all_out):
                self._finish(terminated=True)
                return
        self._advance_world(self.max_t)
        self.t = self.max_t
        self._finish(terminated=math.isfinite(self.t_all_out))

    def _finish(self, terminated: bool) -> None:
        self.done = True
        self.terminated = terminated
        self.truncated = not terminated
        self.current = None

    def step(self, action: int) -> None:
        """Start ``action`` for the current scout (0 = explore, i = exploit fire i-1), run on."""
        if self.done or self.current is None:
            raise RuntimeError("step() called on a finished episode")
        i = self.current
        self.n_decisions += 1
        fires = sorted(self.tracks)
        if action == 0 or not (1 <= action <= len(fires)):
            if action != 0:
                raise ValueError(f"action {action} is not available (valid: 0..{len(fires)})")
            self._start_explore(i)
        else:
            self._start_exploit(i, fires[action - 1])
        self._run()

    # ------------------------------------------------------------------ actions
    def _start_explore(self, i: int) -> None:
        ch, p, v = self.chunks[i], self.ptr[i], self.team.scout_speed_m_s
        k = min(ch.m, self._explore_k)
        xy = ch.xy2[p : p + k]
        (x0, y0), (sx, sy) = self._sweep_xy[i][p], self.scout_pos[i]
        d0 = math.hypot(x0 - sx, y0 - sy)
        times = self.t + (d0 + ch.cum2[p : p + k] - ch.cum2[p]) / v
        n_ok = max(int(times.searchsorted(self.t + self.cfg.explore_max_s, side="right")), 1)
        xy, times = xy[:n_ok], times[:n_ok]
        ids, q = self.world.positions(exclude=self._by_spot)  # the unknown live spots
        stop, seen = n_ok - 1, ()
        if len(ids):
            sc_cells, sp_cells = self._sweep_cells[i][p : p + n_ok], self._cells(q)
            near = np.abs(sc_cells[:, None, :] - sp_cells[None, :, :]) <= self.fov // 2  # per axis
            inside = near[:, :, 0] & near[:, :, 1]
            hit = inside & (self.rng.random(inside.shape) < self.sc.scouts.detection_probability)
            first = hit.ravel().nonzero()[0]  # np.flatnonzero; row-major: the first hit is in the first row with one
            if len(first):
                stop = int(first[0]) // hit.shape[1]
                seen = tuple(int(s) for s in ids[hit[stop]])
        self.scout_pos[i] = (float(xy[stop, 0]), float(xy[stop, 1]))
        self.ptr[i] = (p + stop + 1) % ch.m
        self._push(float(times[stop]), _IDLE, (i, seen, -1))

    def _start_exploit(self, i: int, tid: int) -> None:
        e, n, _ = self._track_state(self.tracks[tid], self.t)
        travel = math.hypot(e - self.scout_pos[i][0], n - self.scout_pos[i][1]) / self.team.scout_speed_m_s
        self._exploit_start[i] = (self.t, travel)
        self.scout_pos[i] = (e, n)
        self._push(self.t + travel + self.team.observe_time_s, _OBSERVED, (i, tid))

    def _do_observed(self, t: float, i: int, tid: int, waited: bool = False) -> None:
        tr = self.tracks.get(tid)
        if tr is None or not self.tankers:  # out before we got there (or no tanker to call)
            self._push(t, _IDLE, (i, None, -1))
            return
        self._observe(tr.spot_id, t, i, self.obs_pos_std, self.obs_vel_std)
        self.scout_pos[i] = (tr.e, tr.n)
        self._detect_around(i, t)
        if self.planner_mode:
            self._dispatch_planned(t, i, tid, waited)
            return
        e, n, speed, sv = tr.e, tr.n, math.hypot(tr.ve, tr.vn), tr.vel_std
        infos = [TankerInfo(tk.e, tk.n, tk.free_at, tk.loads) for tk in self.tankers]
        k, t_ub = choose_tanker(infos, e, n, speed, sv, t, self.team)
        t_drop, pe, pn, heading = self._intercept(self.tankers[k], tr, t)
        self._reserve(k, t_drop, pe, pn)
        tr.exploited += 1
        tr.pending += 1
        self._push(t_drop, _DROP, (k, (tid,), pe, pn, heading, i))
        if self.cfg.during_service == "explore":
            self._push(t, _IDLE, (i, None, -1))
        else:
            self._push(max(t + t_ub, t_drop) if math.isfinite(t_ub) else t_drop, _IDLE, (i, None, tid))

    # ------------------------------------------------------------------ planner-mode tankers
    #: Hand-over lead: the ground station's first-sortie hand-over estimate (2 s) plus the roll reversal.
    _lead_s = 2.0 + ROLL_REVERSAL_S

    def _at_staging(self, k: int, t: float, e: float, n: float, heading: float | None = None,
                    loads: int | None = None, launched_at: float | None = None) -> _Tanker:
        """Tanker ``k`` flying from ``(e, n)`` (heading, if known) at ``t`` back to its staging point."""
        se, sn = self.staging[k]
        v = self.team.tanker_speed_m_s
        if heading is None:
            dist = math.hypot(se - e, sn - n)
        else:
            dist = dubins_to_point((e, n, heading), (se, sn), self.team.tanker_radius_m)[0]
        # it loiters there; its next sortie starts facing the map centre (the mission's pose on the
        # loiter circle varies: this is the favourable end of it)
        m = self.sc.map
        h = math.atan2(0.5 * m.width_m - se, 0.5 * m.height_m - sn) % (2 * math.pi)
        return _Tanker(se, sn, t + dist / v, self.sc.tankers.capacity_drops if loads is None else loads, h,
                       t if launched_at is None else launched_at)

    def _planner_target(self, tid: int, t: float) -> LinearGaussianTarget:
        tr = self.tracks[tid]
        e, n, std = self._track_state(tr, t)
        return LinearGaussianTarget(tid, (e, n), (tr.ve, tr.vn), np.eye(2) * std**2, np.eye(2) * tr.vel_std**2,
                                    process_noise_m2_s=self.q_pos, scout_altitude_m=self.sc.scouts.altitude_m)

    def _dispatch_planned(self, t: float, i: int, tid: int, waited: bool) -> None:
        """The exploit hand-over through the shared decision code (``policy.dispatch``), with the
        ground station's rules: only tankers back at staging are asked; with none, the scout
        keeps observing until the first is back (at most ``max_tanker_wait_s``), then decides again."""
        free = [k for k, tk in enumerate(self.tankers) if tk.free_at <= t]
        if not free:
            t_back = min(tk.free_at for tk in self.tankers)
            if not waited and t_back - t <= self.max_wait_s:
                self._push(t_back, _OBSERVED, (i, tid, True))
            else:
                self.plan_log.append({"t_s": t, "t_ub_s": None, "n_points": 0, "why": "no_tanker"})
                self._push(t, _IDLE, (i, None, tid))
            return
        busy = {j for j, tr in self.tracks.items() if tr.pending > 0}
        # dispatch hands over only the fires within half a footprint of the first that are not busy
        # (policy.dispatch.handover_targets): build the planner's targets for those alone, by the same test
        e0, n0, _ = self._track_state(self.tracks[tid], t)
        reach = 0.5 * self.pcfg.fov_width_m
        near = []
        for j in sorted(self.tracks):
            if j != tid:
                if j in busy:
                    continue
                e, n, _ = self._track_state(self.tracks[j], t)
                if not math.hypot(e - e0, n - n0) <= reach:
                    continue
            near.append(j)
        targets = [self._planner_target(j, t) for j in near]
        first = next(g for g in targets if g.id == tid)
        infos = self.tanker_infos()
        states = [planning_tanker(self.sc, k, (self.tankers[k].e, self.tankers[k].n), self.tankers[k].heading,
                                  loads_remaining=self.tankers[k].loads, battery_time_left_s=infos[k].battery_left_s,
                                  available_at_s=infos[k].free_at_s) for k in free]
        alloc = dispatch(first, targets, states, self.pcfg, t, busy)
        tr = self.tracks[tid]
        tr.exploited += 1
        if alloc is None:  # nobody can serve: the scout decides again (the ground station's plan failure)
            self.plan_log.append({"t_s": t, "t_ub_s": None, "n_points": 0, "why": "plan"})
            self._push(t, _IDLE, (i, None, tid))
            return
        k, plan = alloc.tanker_id, alloc.plan
        tk = self.tankers[k]
        pts = plan.points[: tk.loads]
        for p in pts:
            for j in p.track_ids:
                if j in self.tracks:
                    self.tracks[j].pending += 1
            self._push(t + p.expected_arrival_s, _DROP, (k, p.track_ids, p.e_m, p.n_m, p.heading_rad, i))
        last = pts[-1]
        t_end = t + last.expected_arrival_s
        loads = tk.loads - len(pts)
        bat_left = self.sc.tankers.battery_s - (t_end - tk.launched_at)
        v, r = self.team.tanker_speed_m_s, self.team.tanker_radius_m
        home = (self.sc.site.airbase_e_m, self.sc.site.airbase_n_m)
        back_s = dubins_to_point((last.e_m, last.n_m, last.heading_rad), home, r)[0] / v
        if loads <= 0 or bat_left < 2.0 * back_s + 600.0:  # empty or low: home, reload, back to staging
            t_up = t_end + back_s + self.sc.tankers.reload_time_s
            self.tankers[k] = self._at_staging(k, t_up, *home)
        else:
            self.tankers[k] = self._at_staging(k, t_end, last.e_m, last.n_m, last.heading_rad, loads, tk.launched_at)
        t_ub = float(plan.t_ub_s) if plan.t_ub_s is not None else t_end - t
        t0, travel = self._exploit_start[i]
        self.plan_log.append({"t_s": t, "t_ub_s": t_ub, "n_points": len(pts), "cut": plan.cut_reason,
                              "flown_s": t_end - t,
                              "travel_s": travel, "observe_s": self.team.observe_time_s,
                              "wait_s": max(t - t0 - travel - self.team.observe_time_s, 0.0)})
        if self.cfg.during_service == "explore":
            self._push(t, _IDLE, (i, None, -1))
        else:
            self._push(t + t_ub, _IDLE, (i, None, tid))

    def _detect_around(self, i: int, t: float) -> None:
        """While observing, the scout also sees the spots around it: unknown ones inside its FOV
        box (v1), and in planner mode every live spot within half a camera footprint, known or not,
        at observation precision (the ground station's camera sees them all for observe_time_s,
        and the hand-over includes exactly these: ``policy.dispatch.handover_targets``)."""
        if self.planner_mode:
            ids, q = self.world.positions()
            if not len(ids):
                return
            he, hn = self.scout_pos[i]
            near = np.hypot(q[:, 0] - he, q[:, 1] - hn) <= 0.5 * self.pcfg.fov_width_m
            for sid in ids[near]:
                self._observe(int(sid), t, i, self.obs_pos_std, self.obs_vel_std)
            return
        ids, q = self.world.positions(exclude=self._by_spot)
        if not len(ids):
            return
        here = self._cells(np.array([self.scout_pos[i]]))[0]
        near = np.all(np.abs(self._cells(q) - here) <= self.fov // 2, axis=1)
        for sid in ids[near]:
            self._observe(int(sid), t, i, self.obs_pos_std, self.obs_vel_std)

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        """Integer ``(ix, iy)`` cells of ENU points, clipped onto the map (the FOV is counted in cells)."""
        m = self.sc.map
        # truncation instead of floor: the two differ only below 0, which the clip maps to 0 either way
        c = (np.asarray(xy, dtype=float) / m.cell_size_m).astype(np.int64)
        return np.minimum(np.maximum(c, 0), self._cell_hi)

    def _intercept(self, tk: _Tanker, tr: _Track, t: float):
        """True drop time on the predicted track: the planner's exact intercept, |d + w tau| = v tau."""
        info = TankerInfo(tk.e, tk.n, tk.free_at, tk.loads)
        t0, se, sn = _start(info, t, self.team)
        tau0 = t0 - tr.t_obs
        d = (tr.e + tr.ve * tau0 - se, tr.n + tr.vn * tau0 - sn)
        tau = intercept_time(d, (tr.ve, tr.vn), self.team.tanker_speed_m_s)
        if tau is None:  # a fire faster than the tanker: the scenario's speeds make this impossible
            raise RuntimeError(f"a tanker at {self.team.tanker_speed_m_s} m/s cannot catch a track moving at "
                               f"{math.hypot(tr.ve, tr.vn):.2f} m/s")
        pe, pn = tr.e + tr.ve * (tau0 + tau), tr.n + tr.vn * (tau0 + tau)
        heading = math.atan2(pe - se, pn - sn) if (pe - se) ** 2 + (pn - sn) ** 2 > 1e-6 else 0.0
        return t0 + tau, pe, pn, heading

    def _reserve(self, k: int, t_drop: float, pe: float, pn: float) -> None:
        tk, team = self.tankers[k], self.team
        if tk.loads <= 0:
            tk.loads = team.capacity_drops
        tk.loads -= 1
        tk.e, tk.n, tk.free_at = pe, pn, t_drop
        if tk.loads <= 0:  # empty: fly home and reload straight away
            tk.free_at += math.hypot(team.airbase_e_m - pe, team.airbase_n_m - pn) / team.tanker_speed_m_s
            tk.free_at += team.reload_time_s
            tk.e, tk.n, tk.loads = team.airbase_e_m, team.airbase_n_m, team.capacity_drops

    def _do_drop(self, k: int, tids: tuple, pe: float, pn: float, heading: float, scout: int) -> None:
        tc = self.sc.tankers
        self.world.apply_drop(DropFootprint(pe, pn, heading, tc.drop_length_m, tc.drop_width_m))
        self.n_drops += 1
        for tid in tids:
            tr = self.tracks.get(tid)
            if tr is not None:
                tr.pending = max(tr.pending - 1, 0)
        self._drop_scout = scout  # retardant kills happen only inside apply_drop: this drop's scout earned them
        self._scan_world_events()
        self._drop_scout = -1

    # ------------------------------------------------------------------ results
    def metrics(self) -> EpisodeMetrics:
        g = self.gamma
        disc = discounted_sum(self.reward_log, g)
        tot = sum(r for _, r in self.reward_log)
        found_all = len(self.found_t.keys() & self.initial_ids) == len(self.initial_ids)
        t_find = max((self.found_t[s] for s in self.initial_ids), default=0.0) if found_all else self.max_t
        ext = math.isfinite(self.t_all_out)
        return EpisodeMetrics(disc, tot, t_find, self.t_all_out if ext else self.max_t, found_all, ext,
                              self.n_decisions, self.n_drops, float(self.t))
