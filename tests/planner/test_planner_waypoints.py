"""The waypoint-list loop: every cut reason in a constructed case, JSON, allocation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner import LinearGaussianTarget, PlannerConfig, TankerState, allocate, build_waypoint_list
from planner.allocation import rank_tankers


def tgt(i, e, n, v=(0.0, 0.0), pos_var=1.0, vel_var=1e-4, q=0.0):
    return LinearGaussianTarget(i, (e, n), v, np.eye(2) * pos_var, np.eye(2) * vel_var, q)


def tanker(i=1, pos=(0.0, 0.0), heading=0.0, speed=60.0, radius=200.0, loads=4, battery=3600.0, avail=0.0,
           home=None):
    return TankerState(i, pos, heading, 0.8 * speed, 1.2 * speed, speed, speed / radius, radius, loads, battery,
                       avail, home)


ROW = [tgt(i, 300.0 * (i + 1), 1000.0) for i in range(5)]
CFG = PlannerConfig(case=2, teb_radius_m=50.0)


def test_exhausted_and_plan_contents():
    plan = build_waypoint_list(ROW[:3], tanker(), config=CFG)
    assert plan.cut_reason == "exhausted" and plan.n_points == 3
    arr = [p.arrival_bound_s for p in plan.points]
    assert all(np.diff(arr) > 0) and plan.t_ub_s == arr[-1]
    assert all(p.expected_arrival_s <= p.arrival_bound_s for p in plan.points)
    assert plan.guarantee == pytest.approx(0.95**3)
    assert sorted(plan.order) == [0, 1, 2] and plan.path_length_m >= math.hypot(900, 1000)
    json.dumps(plan.to_dict(), allow_nan=False)


def test_capacity_cut():
    plan = build_waypoint_list(ROW, tanker(loads=2), config=CFG)
    assert plan.cut_reason == "capacity" and plan.n_points == 2
    empty = build_waypoint_list(ROW, tanker(loads=0), config=CFG)
    assert empty.n_points == 0 and empty.cut_reason == "capacity"
    one = PlannerConfig(case=2, teb_radius_m=50.0, max_points=1)
    assert build_waypoint_list(ROW, tanker(), config=one).n_points == 1


def test_teb_cut_on_a_later_point_and_on_the_first():
    blurry = [ROW[0], tgt(9, 600.0, 1000.0, vel_var=5.0)]  # its covariance explodes with time
    plan = build_waypoint_list(blurry, tanker(), config=CFG, first_id=0)
    assert plan.cut_reason == "teb" and [p.track_ids for p in plan.points] == [(0,)]
    assert plan.points[0].teb <= 1.0
    first_bad = build_waypoint_list(blurry, tanker(), config=CFG, first_id=9)
    assert first_bad.n_points == 0 and first_bad.cut_reason == "teb" and first_bad.t_ub_s == 0.0
    # The literal trace form cuts too when its threshold is tight.
    lit = build_waypoint_list(blurry, tanker(), config=PlannerConfig(case=2, teb_mode="trace",
                                                                     teb_trace_threshold=1.2), first_id=0)
    assert lit.cut_reason == "teb" and lit.n_points == 1


def test_battery_cut_with_and_without_the_way_home():
    full = build_waypoint_list(ROW[:3], tanker(), config=CFG)
    t2 = full.points[1].arrival_bound_s
    plan = build_waypoint_list(ROW[:3], tanker(battery=t2 + 1.0), config=CFG)
    assert plan.cut_reason == "battery" and plan.n_points == 2
    home = build_waypoint_list(ROW[:3], tanker(battery=t2 + 1.0, home=(0.0, 0.0)), config=CFG)
    assert home.cut_reason == "battery" and home.n_points < 2
    none = build_waypoint_list(ROW[:3], tanker(battery=1.0), config=CFG)
    assert none.n_points == 0 and none.cut_reason == "battery"


@pytest.mark.parametrize("battery", [0.0, 1.0, -5.0, math.nan])
def test_a_battery_that_cannot_cover_the_first_point_gives_no_bound(battery):
    """Not T_UB = 0 or the battery time (a "bound" that is certainly broken): no bound, and why."""
    plan = build_waypoint_list(ROW[:3], tanker(battery=battery), config=CFG)
    assert plan.n_points == 0 and plan.cut_reason == "battery" and plan.t_ub_s is None
    json.dumps(plan.to_dict(), allow_nan=False)
    alloc = allocate(ROW[:3], [tanker(battery=battery)], CFG)
    assert alloc.tanker_id is None and alloc.tried == ((1, "battery"),)


def test_escape_cut_case3():
    fast = [tgt(i, 300.0 * (i + 1), 1000.0, v=(0.2, 0.0)) for i in range(3)]
    cfg = PlannerConfig(case=3, teb_radius_m=50.0, scout_speed_m_s=0.5, fov_width_m=1e6, alpha=0.05)
    plan = build_waypoint_list(fast, tanker(), config=cfg, first_id=0)
    # n = 2 makes v_P/2 - 2 zeta (n-1) <= 0: Eq. 29 has no finite root.
    assert plan.cut_reason == "escape" and plan.n_points == 1
    one = PlannerConfig(case=2, teb_radius_m=50.0, max_points=1)
    assert plan.t_ub_s >= build_waypoint_list(fast, tanker(), config=one, first_id=0).t_ub_s  # spread adds time


def test_no_bound_when_fires_outrun_the_tanker():
    runaway = [tgt(0, 500.0, 500.0, v=(70.0, 0.0))]
    plan = build_waypoint_list(runaway, tanker(), config=CFG)
    assert plan.n_points == 0 and plan.cut_reason == "no_bound" and plan.t_ub_s is None
    d = plan.to_dict()
    assert d["t_ub_s"] is None
    json.dumps(d, allow_nan=False)


def test_waiting_for_availability_delays_every_point():
    now = build_waypoint_list(ROW[:2], tanker(), config=CFG)
    later = build_waypoint_list(ROW[:2], tanker(avail=130.0), now_s=100.0, config=CFG)
    assert later.points[0].arrival_bound_s == pytest.approx(now.points[0].arrival_bound_s + 30.0, abs=0.5)


def test_steiner_zone_members_share_one_point():
    pts = [tgt(0, 500.0, 500.0), tgt(1, 515.0, 505.0), tgt(2, 900.0, 900.0)]
    plan = build_waypoint_list(pts, tanker(), config=CFG)
    assert sorted(len(p.track_ids) for p in plan.points) == [1, 2]
    z = next(p for p in plan.points if len(p.track_ids) == 2)
    for t in pts[:2]:
        assert math.hypot(z.e_m - t.position_m[0], z.n_m - t.position_m[1]) <= CFG.steiner_delta_m


def test_non_finite_tracks_are_skipped_not_fatal():
    bad = LinearGaussianTarget(42, (np.nan, 3.0), (0.0, 0.0), np.eye(2), np.eye(2) * 1e-4)
    plan = build_waypoint_list(ROW[:2] + [bad], tanker(), config=CFG)
    assert plan.skipped_ids == (42,) and plan.n_points == 2
    assert build_waypoint_list([bad], tanker(), config=CFG).skipped_ids == (42,)
    json.dumps(plan.to_dict(), allow_nan=False)
    with pytest.raises(ValueError):
        tanker(pos=(np.inf, 0.0))


def test_bad_first_id():
    with pytest.raises(ValueError):
        build_waypoint_list(ROW, tanker(), config=CFG, first_id=99)
    assert build_waypoint_list([], tanker(), config=CFG).n_points == 0


def test_allocation_recruits_a_faster_tanker_when_teb_fails():
    fire = [tgt(0, 300.0, 0.0, vel_var=0.02)]  # trace P = 2 + 0.04 tau^2: TEB(r=20) fails after ~100 s
    slow = tanker(1, pos=(0.0, 0.0), heading=math.pi / 2, speed=2.0, radius=5.0)  # near, 150 s away
    fast = tanker(2, pos=(-1500.0, 0.0), heading=math.pi / 2, speed=60.0)        # far, 30 s away
    cfg = PlannerConfig(case=2, teb_radius_m=20.0)
    alloc = allocate(fire, [fast, slow], cfg)
    assert alloc.tanker_id == 2 and alloc.tried == ((1, "teb"),)
    assert alloc.plan.n_points == 1
    json.dumps(alloc.to_dict(), allow_nan=False)
    assert allocate(fire, [slow], cfg).tanker_id is None
    empty = tanker(3, pos=(0.0, 0.0), loads=0)
    assert allocate(fire, [empty, fast], cfg).tried == ((3, "capacity"),)


def test_rank_prefers_idle_then_near():
    a = tanker(1, pos=(1000.0, 0.0))
    b = tanker(2, pos=(10.0, 0.0), avail=50.0)
    c = tanker(3, pos=(500.0, 0.0))
    assert [t.id for t in rank_tankers((0.0, 0.0), [a, b, c], now_s=0.0)] == [3, 1, 2]
    assert [t.id for t in rank_tankers((0.0, 0.0), [a, b, c], now_s=60.0)] == [2, 3, 1]


class _ProtocolOnly:
    """A target exposing only the PlannerTarget protocol (no fast paths), like a foreign Track."""

    def __init__(self, inner):
        self._t = inner
        self.id, self.position_m, self.velocity_m_s = inner.id, inner.position_m, inner.velocity_m_s

    def position_at(self, tau_s):
        return self._t.position_at(tau_s)

    def position_cov_at(self, tau_s):
        return self._t.position_cov_at(tau_s)

    def innovation_cov_at(self, tau_s, scout_pose=None):
        return self._t.innovation_cov_at(tau_s, scout_pose)

    def speed_quantile(self, alpha):
        return self._t.speed_quantile(alpha)


def test_any_protocol_target_gives_the_same_plan():
    ts = [tgt(i, 200.0 * i + 100.0, 700.0 + 30.0 * i, v=(0.1, 0.05), vel_var=1e-3) for i in range(6)]
    for mode in ("position", "trace"):
        cfg = PlannerConfig(case=3, teb_mode=mode, teb_radius_m=40.0, teb_trace_threshold=2.0)
        a = build_waypoint_list(ts, tanker(loads=8), config=cfg)
        b = build_waypoint_list([_ProtocolOnly(t) for t in ts], tanker(loads=8), config=cfg)
        assert a.to_dict() == b.to_dict() and a.n_points >= 2


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 25), st.sampled_from([1, 2, 3]), st.integers(0, 6))
def test_plan_invariants_on_random_inputs(seed, n, case, loads):
    rng = np.random.default_rng(seed)
    ts = [LinearGaussianTarget(i, rng.uniform(0, 1000, 2), rng.normal(0, 0.3, 2), np.eye(2) * rng.uniform(0.1, 20),
                               np.eye(2) * rng.uniform(0, 0.05), rng.uniform(0, 0.1)) for i in range(n)]
    speed = float(rng.uniform(5, 80))
    tk = tanker(pos=rng.uniform(-800, 0, 2), heading=float(rng.uniform(0, 6.3)), speed=speed,
                radius=float(rng.uniform(1, 400)), loads=loads, battery=float(rng.uniform(10, 2000)),
                avail=float(rng.uniform(0, 50)), home=(0.0, 0.0) if rng.random() < 0.5 else None)
    cfg = PlannerConfig(case=case, alpha=float(rng.uniform(0.01, 0.4)), teb_radius_m=float(rng.uniform(5, 100)))
    plan = build_waypoint_list(ts, tk, config=cfg, first_id=int(rng.integers(n)) if rng.random() < 0.5 else None)
    json.dumps(plan.to_dict(), allow_nan=False)
    assert plan.cut_reason in ("teb", "battery", "capacity", "escape", "no_bound", "exhausted")
    assert plan.n_points <= loads
    assert plan.guarantee == pytest.approx((1 - cfg.alpha) ** plan.n_points)
    if plan.n_points == 0:
        return
    arr = np.array([p.arrival_bound_s for p in plan.points])
    assert np.all(np.isfinite(arr)) and np.all(arr >= tk.available_at_s - 1e-9) and np.all(np.diff(arr) >= 0)
    assert plan.t_ub_s == arr[-1] and plan.t_ub_s - tk.available_at_s <= tk.battery_time_left_s + 1e-9
    assert all(p.teb <= 1.0 and p.expected_arrival_s <= p.arrival_bound_s + 1e-9 for p in plan.points)
    ids = [i for p in plan.points for i in p.track_ids]
    assert len(ids) == len(set(ids)) and list(plan.order) == ids
    by_id = {t.id: t for t in ts}
    for p in plan.points:  # every member within Delta of the point, once the aim drift is undone
        members = [by_id[i] for i in p.track_ids]
        vbar = np.mean([t.velocity_m_s for t in members], axis=0)
        centre = np.array([p.e_m, p.n_m]) - vbar * p.expected_arrival_s
        assert all(math.hypot(*(t.position_m - centre)) <= cfg.steiner_delta_m + 1e-6 for t in members)
