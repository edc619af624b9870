"""Flying the returned plan exactly, with no uncertainty, meets every point's arrival bound.

Issue 13: the planner fitted headings and legs on the fires' current positions, then moved the
aims by the expected drift, so flying the returned points and headings missed a bound in about
1 of 14 random plans (by up to a full turn circle). Here every plan is flown independently of
the planner's arithmetic: per leg the shortest Dubins path between consecutive returned poses
(the run-in's start with the point's heading, then the run-in straight), checked to end on
that pose by flying its arcs and straights here, at the planning speed; the fires move in
straight lines at their mean velocity (the noise-free world).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner import LinearGaussianTarget, PlannerConfig, TankerState, build_waypoint_list
from planner.dubins import dubins_shortest

G = 9.80665
#: The paper scenario's tanker (sitl/scenarios/paper.toml [tankers]): 65 m/s cruise, 35 deg bank.
PAPER = dict(v_min=50.0, v=65.0, v_max=80.0, radius=65.0 ** 2 / (G * math.tan(math.radians(35.0))), run_in=2700.0)
RATIOS = (0.001, 0.01, 0.07, 0.15, 0.3, 0.45)  # fire speed / tanker speed


def random_problem(rng, kind: str, run_in: bool, case: int | None = None, vel_std_frac: float = 0.05,
                   ratios=RATIOS, spread=(0.3, 1.0)):
    """Fires on a 1 km map, a tanker (the paper's, or a slower one), a config; all random.
    Fire speeds are ``ratio * v`` times a factor drawn from ``spread``; each fire's velocity
    posterior has a standard deviation of ``vel_std_frac * ratio * v``."""
    if kind == "paper":
        v, v_min, v_max, radius, run = PAPER["v"], PAPER["v_min"], PAPER["v_max"], PAPER["radius"], PAPER["run_in"]
    else:
        v = float(rng.uniform(5.0, 20.0))
        v_min, v_max, radius, run = 0.8 * v, 1.2 * v, float(rng.uniform(10.0, 100.0)), float(rng.uniform(20, 200))
    ratio = float(rng.choice(ratios))
    targets = []
    for i in range(int(rng.integers(1, 11))):
        ang, speed = rng.uniform(0, 2 * math.pi), ratio * v * rng.uniform(*spread)
        vel = (speed * math.sin(ang), speed * math.cos(ang))
        targets.append(LinearGaussianTarget(i, rng.uniform(0, 1000, 2), vel, np.eye(2),
                                            np.eye(2) * (vel_std_frac * ratio * v) ** 2, 0.01))
    tanker = TankerState(1, rng.uniform(-500, 1500, 2), float(rng.uniform(0, 2 * math.pi)), v_min, v_max, v,
                         None, radius, int(rng.integers(2, 9)), math.inf,
                         float(rng.uniform(0, 30)) if rng.random() < 0.3 else 0.0)
    cfg = PlannerConfig(case=int(rng.integers(1, 4)) if case is None else case, alpha=float(rng.uniform(0.02, 0.3)),
                        teb_radius_m=1e4, fov_width_m=300.0, scout_speed_m_s=20.0, run_in_m=run if run_in else 0.0)
    return targets, tanker, cfg


def _right(h):
    return np.array([math.cos(h), -math.sin(h)])


def end_pose(path):
    """Fly a Dubins path's segments: arcs as rotations about their turn centre (compass
    heading, right turn = +), straights along the heading."""
    p, h = np.array(path.start[:2], dtype=float), path.start[2]
    for kind, seg in zip(path.word, path.segments_m):
        if kind == "S":
            p = p + seg * np.array([math.sin(h), math.cos(h)])
            continue
        side = 1.0 if kind == "R" else -1.0
        centre = p + side * path.radius_m * _right(h)
        h = h + side * seg / path.radius_m
        p = centre - side * path.radius_m * _right(h)
    return p, h % (2 * math.pi)


def fly(plan, tanker, cfg):
    """Arrival time at each returned point of a tanker flying exactly the returned poses."""
    v = tanker.speed_m_s(cfg.speed_source)
    radius = tanker.turn_radius_m(v)
    run = cfg.run_in_m
    pose, t, out = (*tanker.position_m, tanker.heading_rad), tanker.available_at_s, []
    for p in plan.points:
        u = np.array([math.sin(p.heading_rad), math.cos(p.heading_rad)])
        goal = np.array([p.e_m, p.n_m]) - run * u
        path = dubins_shortest(pose, (goal[0], goal[1], p.heading_rad), radius)
        q, h = end_pose(path)
        scale = 1.0 + path.length_m
        assert math.hypot(*(q - goal)) < 1e-6 * scale  # the path really ends on the pose
        assert abs((h - p.heading_rad + math.pi) % (2 * math.pi) - math.pi) < 1e-6
        t += (path.length_m + run) / v
        out.append(t)
        pose = (p.e_m, p.n_m, p.heading_rad)
    return np.array(out)


def check_plans(seed: int, n_plans: int, kind: str, run_in: bool):
    """Every point of every plan is reached by its bound. Returns, per lone fire served, the
    ratio fire speed / tanker speed and how far the fire is from the aim when the tanker is there."""
    rng = np.random.default_rng(seed)
    points = multi = 0
    out = []
    for _ in range(n_plans):
        targets, tanker, cfg = random_problem(rng, kind, run_in)
        plan = build_waypoint_list(targets, tanker, config=cfg)
        if not plan.points:
            continue
        flown = fly(plan, tanker, cfg)
        bound = np.array([p.arrival_bound_s for p in plan.points])
        assert np.all(flown <= bound * (1 + 1e-12) + 1e-9), (flown - bound).max()
        points += plan.n_points
        multi += plan.n_points >= 2
        by_id = {t.id: t for t in targets}
        for p, t in zip(plan.points, flown):
            if len(p.track_ids) == 1:  # a lone fire: noise-free, it is at the aim when the tanker is
                fire = by_id[p.track_ids[0]]
                miss = math.hypot(*(fire.position_at(t) - (p.e_m, p.n_m)))
                assert (miss / cfg.teb_radius_m) ** 2 <= p.teb + 1e-12  # an aim error is charged to the TEB
                out.append((math.hypot(*fire.velocity_m_s) / tanker.cruise_speed_m_s, miss))
    assert multi >= 0.3 * n_plans and points >= 1.5 * n_plans  # the lists are not trivial
    return np.array(out)


def check_aims(ratio_miss):
    """Aims settle (the mean fire within 5 cm of the aim at the flown arrival) for nearly every
    fire up to 1 % of the tanker's speed (the paper's fires move at < 0.2 % of its tanker's)
    and for most faster ones. Not for all: when a fire crosses the rim of the tanker's turning
    circle, the shortest flight to it jumps (about 60 s on the paper's tanker), and no aim is
    met on time; the planner then keeps the smallest miss and charges it to the TEB."""
    ratio, miss = ratio_miss.T
    settled = miss <= 0.05 + 1e-9
    assert np.mean(settled[ratio <= 0.01]) >= 0.995
    assert np.mean(settled) >= 0.85


@pytest.mark.parametrize("kind,run_in", [("paper", False), ("paper", True), ("slow", False), ("slow", True)])
def test_flying_the_returned_plan_meets_every_arrival_bound(kind, run_in):
    check_aims(check_plans(13, 150, kind, run_in))


@pytest.mark.slow
@pytest.mark.parametrize("kind,run_in", [("paper", False), ("paper", True), ("slow", False), ("slow", True)])
def test_flying_thousands_of_returned_plans_meets_every_arrival_bound(kind, run_in):
    check_aims(check_plans(1300, 1000, kind, run_in))
