"""Monte Carlo: T_UB covers the true service time with frequency >= (1 - alpha)^n, per case.

The fires' true velocities are drawn from the tracks' posteriors; the tanker flies the planned
route at its planning speed: on each leg it spends the leg's turning overhead (the Dubins
length between the plan's consecutive returned poses, plus the run-in, minus their straight
distance: what flying the returned plan costs beyond the chord), then flies straight to
intercept the zone's true centroid (solved here by bisection, not by the planner's closed
form). In Case 3 it then covers the grown fire (Eq. 42 with the true velocity components)
while following it. Coverage is checked per plan, on constructed lists and on many random ones.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner import LinearGaussianTarget, PlannerConfig, TankerState, build_waypoint_list
from planner.dubins import dubins_length, dubins_shortest, sample_path

SAMPLES = 4000


def _targets(rng, n_zones, pair=True, vel=(0.8, 0.3), vel_var=0.05, jitter=0.2):
    out, k = [], 0
    for z in range(n_zones):
        c = np.array([250.0 * (z + 1), 150.0 * ((-1) ** z) + 600.0])
        members = [c, c + (8.0, 5.0)] if (pair and z == 1) else [c]
        for m in members:
            v = np.array(vel) + rng.normal(0, jitter, 2)
            out.append(LinearGaussianTarget(k, m, v, np.eye(2), np.eye(2) * vel_var, 0.01))
            k += 1
    return out


def _tanker(speed, radius):
    return TankerState(1, (0.0, 0.0), 0.5, 0.7 * speed, 1.3 * speed, speed, speed / radius, radius, 8, 1e5)


def _legs(plan, targets, tk, radius, run_in_m=0.0):
    """Per point (zone member indices, zone centre now, turning overhead of the flown leg).

    The overhead is that of the plan as returned: the Dubins path from the previous returned
    pose (the tanker's, first) to this point's (to the run-in's start with the point's heading,
    then the run-in), minus the straight distance between the two points."""
    from planner.zones import min_enclosing_circle

    by_id = {t.id: i for i, t in enumerate(targets)}
    pose = (*tk.position_m, tk.heading_rad)
    out = []
    for p in plan.points:
        idx = [by_id[i] for i in p.track_ids]
        c = min_enclosing_circle(np.array([targets[i].position_m for i in idx]))[0]
        u = np.array([math.sin(p.heading_rad), math.cos(p.heading_rad)])
        aim = np.array([p.e_m, p.n_m])
        start = aim - run_in_m * u
        length = dubins_length(pose, (start[0], start[1], p.heading_rad), radius) + run_in_m
        out.append((idx, c, length - math.hypot(aim[0] - pose[0], aim[1] - pose[1])))
        pose = (p.e_m, p.n_m, p.heading_rad)
    return out


def _true_times(plan, targets, tk, speed, radius, rng, spread_w=None, run_in_m=0.0, per_point=False,
                samples=SAMPLES):
    """Vectorised true service time to the last point (or to every point) for velocity draws."""
    vs = np.stack([rng.multivariate_normal(t.velocity_m_s, t.velocity_cov, samples) for t in targets], axis=1)
    pos = np.tile(tk.position_m, (samples, 1))
    t = np.full(samples, float(tk.available_at_s))
    every = []
    for idx, c, over in _legs(plan, targets, tk, radius, run_in_m):
        u = vs[:, idx].mean(axis=1)  # the zone centroid moves with its members' mean velocity
        t = t + max(over, 0.0) / speed
        lo = np.zeros(samples)
        hi = np.full(samples, 1e6)
        for _ in range(80):  # g(tau) = v tau - |q(t + tau) - p| is increasing (|u| < v)
            mid = 0.5 * (lo + hi)
            q = c + u * (t + mid)[:, None]
            ok = speed * mid >= np.hypot(*(q - pos).T)
            hi = np.where(ok, mid, hi)
            lo = np.where(ok, lo, mid)
        t = t + hi
        if spread_w is not None:  # cover the grown fire: ceil(2|ux| T / W) passes of 2|uy| T
            t = t + np.ceil(2 * np.abs(u[:, 0]) * t / spread_w) * 2 * np.abs(u[:, 1]) * t / speed
        pos = c + u * t[:, None]
        every.append(t)
    return np.stack(every, axis=1) if per_point else t


@pytest.mark.parametrize("case,alpha", [(2, 0.05), (2, 0.3), (3, 0.05), (3, 0.3)])
def test_moving_targets_coverage(case, alpha):
    rng = np.random.default_rng(10 + case)
    if case == 2:
        targets, speed, width = _targets(rng, 4), 6.0, 30.0
    else:  # spreading fires: slower, or Eq. 48 has no root for any useful list
        targets, speed, width = _targets(rng, 4, vel=(0.1, 0.05), vel_var=0.002, jitter=0.03), 12.0, 300.0
    radius = 15.0
    tk = _tanker(speed, radius)
    cfg = PlannerConfig(case=case, alpha=alpha, teb_radius_m=1000.0, fov_width_m=width, scout_speed_m_s=20.0)
    plan = build_waypoint_list(targets, tk, config=cfg)
    assert plan.n_points >= 3
    assert any(len(p.track_ids) == 2 for p in plan.points)
    true = _true_times(plan, targets, tk, speed, radius, rng, spread_w=width if case == 3 else None)
    cover = np.mean(true <= plan.t_ub_s)
    assert cover >= plan.guarantee == pytest.approx((1 - alpha) ** plan.n_points)
    # The test has teeth: the mean-velocity arrival is not a bound.
    if case == 2:
        assert np.mean(true <= plan.points[-1].expected_arrival_s) < 0.9


@pytest.mark.parametrize("case", [2, 3])
def test_coverage_with_a_run_in(case):
    """Each leg ends with a straight run-in along the planned heading (the fixed-wing autopilot's
    line-up); T_UB must cover the flown legs. A plan that ignores the run-in does not."""
    rng = np.random.default_rng(30 + case)
    targets = _targets(rng, 3, vel=(0.1, 0.05), vel_var=0.002, jitter=0.03)
    speed, radius, run_in, width = 12.0, 15.0, 120.0, 300.0
    tk = _tanker(speed, radius)
    cfg = PlannerConfig(case=case, alpha=0.05, teb_radius_m=1000.0, fov_width_m=width, scout_speed_m_s=20.0,
                        run_in_m=run_in)
    plan = build_waypoint_list(targets, tk, config=cfg)
    assert plan.n_points >= 2
    spread = width if case == 3 else None
    true = _true_times(plan, targets, tk, speed, radius, rng, spread_w=spread, run_in_m=run_in)
    assert np.mean(true <= plan.t_ub_s) >= plan.guarantee
    # every run-in is in the planned path length, on top of the Dubins parts
    assert plan.path_length_m >= plan.n_points * run_in
    # teeth: the same route's bound without the run-in is exceeded when the run-in is flown
    blind = build_waypoint_list(targets, tk, config=PlannerConfig(
        case=case, alpha=0.05, teb_radius_m=1000.0, fov_width_m=width, scout_speed_m_s=20.0))
    assert blind.t_ub_s < plan.t_ub_s
    if case == 2:  # (Case 3's spread term has slack enough to hide the run-in)
        true_blind = _true_times(blind, targets, tk, speed, radius, rng, run_in_m=run_in)
        assert np.mean(true_blind <= blind.t_ub_s) < blind.guarantee


def test_stationary_case1_is_the_flown_dubins_length():
    rng = np.random.default_rng(5)
    targets = [LinearGaussianTarget(i, p, (0.0, 0.0), np.eye(2), np.zeros((2, 2)))
               for i, p in enumerate(rng.uniform(200, 1200, (5, 2)))]
    speed, radius = 60.0, 150.0
    tk = _tanker(speed, radius)
    plan = build_waypoint_list(targets, tk, config=PlannerConfig(case=1, steiner_delta_m=1.0))
    assert plan.n_points == 5
    pose = (*tk.position_m, tk.heading_rad)
    flown = 0.0
    for p in plan.points:  # fly every leg as sampled poses; the last leg's heading is the plan's
        goal = (p.e_m, p.n_m, p.heading_rad)
        pts = sample_path(dubins_shortest(pose, goal, radius), 1.0)
        flown += np.hypot(*np.diff(pts[:, :2], axis=0).T).sum()
        pose = goal
    assert flown / speed <= plan.t_ub_s
    assert flown / speed == pytest.approx(plan.t_ub_s, rel=1e-3)
    assert plan.path_length_m == pytest.approx(flown, rel=1e-3)


def test_position_teb_bounds_the_miss_probability():
    """E|q - aim|^2 = trace P(t), so by Markov P(miss the drop radius) <= trace P(t) / r^2 <= TEB."""
    rng = np.random.default_rng(7)
    targets = [LinearGaussianTarget(i, rng.uniform(200, 1200, 2), rng.normal(0, 0.3, 2), np.eye(2) * 30.0,
                                    np.eye(2) * 0.02, 0.05) for i in range(5)]
    cfg = PlannerConfig(case=2, teb_radius_m=30.0, steiner_delta_m=1.0)
    tk = _tanker(30.0, 100.0)
    plan = build_waypoint_list(targets, tk, config=cfg)
    assert plan.n_points >= 2
    by_id = {t.id: t for t in targets}
    for p in plan.points:
        t = by_id[p.track_ids[0]]
        x0 = rng.multivariate_normal(t.position_m, t.position_cov_m2, SAMPLES)
        u = rng.multivariate_normal(t.velocity_m_s, t.velocity_cov, SAMPLES)
        tau = p.expected_arrival_s  # the tanker flies to the aim point and is there at this time
        q = x0 + u * tau + rng.normal(scale=math.sqrt(t.process_noise_m2_s * tau), size=x0.shape)
        miss = np.mean(np.hypot(*(q - (p.e_m, p.n_m)).T) > cfg.teb_radius_m)
        assert miss <= p.teb + 0.01
        assert 0.0 < p.teb <= 1.0


def _per_plan_coverage(seed, n_plans, samples):
    """Random plans (the paper's tanker and slower ones, run-in 0 and > 0, Cases 2 and 3,
    velocity posteriors a quarter of the fires' speed wide): for every plan, the fraction of
    velocity draws in which every point's true service time is within its arrival bound."""
    from test_planner_flown import RATIOS, random_problem

    rng = np.random.default_rng(seed)
    rows = []
    for k in range(n_plans):
        kind, run_in, case = ("paper", "slow")[k % 2], k % 4 >= 2, 2 + (k // 4) % 2
        targets, tk, cfg = random_problem(rng, kind, run_in, case=case, vel_std_frac=0.25, ratios=RATIOS[:5])
        plan = build_waypoint_list(targets, tk, config=cfg)
        if not plan.points:
            continue
        v = tk.speed_m_s(cfg.speed_source)
        true = _true_times(plan, targets, tk, v, tk.turn_radius_m(v), rng, run_in_m=cfg.run_in_m, per_point=True,
                           spread_w=cfg.fov_width_m if case == 3 else None, samples=samples)
        bound = np.array([p.arrival_bound_s for p in plan.points])
        expected = np.array([p.expected_arrival_s for p in plan.points])
        rows.append((np.mean(np.all(true <= bound, axis=1)), plan.guarantee, plan.n_points,
                     np.mean(true[:, -1] <= expected[-1])))
    return np.array(rows)


def _check_per_plan(rows, n_plans):
    cover, guarantee, n, mean_cover = rows.T
    assert len(rows) >= 0.5 * n_plans and np.mean(n >= 2) >= 0.5  # (Case 3 cuts some lists to none)
    assert np.all(cover >= guarantee)  # every plan, not only pooled
    # teeth: the same draws overrun the mean-velocity (expected) arrival often
    assert np.mean(mean_cover) < 0.9


def test_coverage_per_plan_on_random_plans():
    _check_per_plan(_per_plan_coverage(21, 80, 1000), 80)


@pytest.mark.slow
def test_coverage_per_plan_on_many_random_plans():
    _check_per_plan(_per_plan_coverage(2100, 800, 4000), 800)
