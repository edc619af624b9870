"""The reachable-polygon rule in the waypoint loop (paper Sec. V-B, Eq. 18; ``reachable_rule``).

Checked against a hand computation, against a second point-in-trapezoid test written here
(half-planes of the four Eq. 18 vertices computed from scratch), and against the planner with
the rule off (identical lists unless the rule cut one, which then is shorter).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from contracts.scenario import ScenarioError, load_scenario
from planner import LinearGaussianTarget, PlannerConfig, TankerState, build_waypoint_list
from planner.scanning import first_unreachable, in_reachable

# A tanker at the origin heading north at 60 m/s, speeds [48, 72], R = 200 m: omega = 0.3 rad/s.
TK = TankerState(1, (0.0, 0.0), 0.0, 48.0, 72.0, 60.0, 0.3, 200.0, 4)


def tgt(i, e, n):
    return LinearGaussianTarget(i, (e, n), (0.0, 0.0), np.eye(2), np.eye(2) * 1e-4)


def cfg(rule="off", dt=10.0):
    return PlannerConfig(case=2, teb_radius_m=50.0, reachable_rule=rule, reachable_dt_s=dt)


def _polar(r, bearing, origin=(0.0, 1000.0)):
    return origin[0] + r * math.sin(bearing), origin[1] + r * math.cos(bearing)


def test_hand_computed_leg_window():
    # First point A = (0, 1000), reached heading north (the chord from the tanker). A second point
    # 100 m from A: dt = 100 / 60 s, phi = 0.3 * dt / 2 = 0.25 rad; the Eq. 18 trapezoid spans
    # bearings +-0.25 between the chords at 80 cos(0.25) = 77.5 m and 120 cos(0.25) = 116.3 m ahead.
    a = tgt(0, 0.0, 1000.0)
    for bearing, inside in ((0.0, True), (0.2, True), (-0.2, True), (0.3, False), (-0.3, False)):
        b = tgt(1, *_polar(100.0, bearing))
        off = build_waypoint_list([a, b], TK, config=cfg(), first_id=0)
        on = build_waypoint_list([a, b], TK, config=cfg("leg"), first_id=0)
        assert off.n_points == 2 and off.cut_reason == "exhausted"  # TEB alone admits it
        if inside:
            assert on.to_dict() == off.to_dict()
        else:
            assert on.n_points == 1 and on.cut_reason == "reachable" and on.points[0].track_ids == (0,)
    # The trapezoid's outer edge is a chord: straight ahead, the leg window admits a point only up
    # to d = 2 R acos(v_cruise / v_max) = 400 acos(5/6) = 233.6 m (Eq. 18's small-window form).
    assert in_reachable((0.0, 1000.0), 0.0, (0.0, 1230.0), 48.0, 72.0, 0.3, 230.0 / 60.0)
    assert not in_reachable((0.0, 1000.0), 0.0, (0.0, 1240.0), 48.0, 72.0, 0.3, 240.0 / 60.0)


def test_hand_computed_step_window_and_the_folded_polygon():
    # dt = 2 s: phi = 0.3 rad, the trapezoid between 96 cos(0.3) = 91.7 m and 144 cos(0.3) = 137.6 m ahead.
    a = tgt(0, 0.0, 1000.0)
    near, mid, far = tgt(1, 0.0, 1060.0), tgt(1, 0.0, 1100.0), tgt(1, 0.0, 1150.0)
    assert build_waypoint_list([a, mid], TK, config=cfg("step", 2.0), first_id=0).n_points == 2
    for b in (near, far):
        plan = build_waypoint_list([a, b], TK, config=cfg("step", 2.0), first_id=0)
        assert plan.n_points == 1 and plan.cut_reason == "reachable"
    # dt = 20 s: phi = 3 rad >= 90 deg, Eq. 18 folds over; the test is then the annulus [960, 1440] m.
    assert in_reachable((0.0, 0.0), 0.0, _polar(1000.0, 2.5, (0.0, 0.0)), 48.0, 72.0, 0.3, 20.0)
    assert not in_reachable((0.0, 0.0), 0.0, _polar(900.0, 0.0, (0.0, 0.0)), 48.0, 72.0, 0.3, 20.0)
    assert not in_reachable((0.0, 0.0), 0.0, (0.0, 50.0), 48.0, 72.0, 0.3, 0.0)  # no window, nothing reachable


def test_the_first_point_is_never_checked_and_the_heading_is_the_incoming_chord():
    # A first point behind the tanker is kept (the scout's handed-over fire); the second point is
    # judged by the chord tanker -> A (south), not by the tanker's own heading (north).
    a, b = tgt(0, 0.0, -1000.0), tgt(1, 0.0, -1100.0)
    plan = build_waypoint_list([a, b], TK, config=cfg("leg"), first_id=0)
    assert plan.n_points == 2 and plan.cut_reason == "exhausted"
    back = [(0.0, -1000.0), (0.0, -900.0)]  # the second point behind the tanker flying south over A
    assert first_unreachable((0.0, 0.0), 0.0, back, 48.0, 72.0, 0.3, 60.0, "leg", 1.0) == 1
    assert first_unreachable((0.0, 0.0), 0.0, back, 48.0, 72.0, 0.3, 60.0, "off", 1.0) is None
    with pytest.raises(ValueError):
        first_unreachable((0.0, 0.0), 0.0, [(0.0, 1.0)], 48.0, 72.0, 0.3, 60.0, "paper", 1.0)


def _inside_trapezoid(p, heading, q, vmin, vmax, omega, dt) -> bool:
    """Second implementation: the four Eq. 18 vertices from scratch, then the point on the inner
    side of each of the convex trapezoid's four edges (cross products)."""
    phi = omega * dt / 2.0
    if phi >= math.pi / 2:
        return vmin * dt <= math.dist(p, q) <= vmax * dt
    def vert(v, side):
        h = heading + side * phi
        return (p[0] + v * dt * math.sin(h), p[1] + v * dt * math.cos(h))
    ring = [vert(vmin, 1), vert(vmax, 1), vert(vmax, -1), vert(vmin, -1)]  # counter-clockwise in (e, n)
    for k in range(4):
        (x1, y1), (x2, y2) = ring[k], ring[(k + 1) % 4]
        if (x2 - x1) * (q[1] - y1) - (y2 - y1) * (q[0] - x1) < -1e-9:  # right of a counter-clockwise edge
            return False
    return True


def _check(seed, n, rule, loads, line=False):
    """Plan with the rule and without; check every admitted next point with the second
    implementation, and that the lists differ only where the rule cut (then shorter).
    ``line``: fires strung out from the tanker (jittered), the layout the rule can admit."""
    rng = np.random.default_rng(seed)
    speed = float(rng.uniform(20, 70))
    radius = float(rng.uniform(30, 300))
    tk = TankerState(3, rng.uniform(-600, 0, 2), float(rng.uniform(0, 6.3)), 0.7 * speed, 1.3 * speed, speed,
                     speed / radius, radius, loads)
    dt = float(rng.uniform(1.0, 20.0))
    centre = rng.uniform(200, 800, 2)
    if line:
        u = (centre - tk.position_m) / math.dist(centre, tk.position_m)
        gap = rng.uniform(30, 150, n) if rule == "leg" else speed * dt * rng.uniform(0.6, 1.3, n)
        xy = centre + np.cumsum(gap)[:, None] * u + rng.uniform(-2, 2, (n, 1)) * np.array([u[1], -u[0]])
        first = 0
    else:
        spread = float(rng.choice([40.0, 150.0, 400.0]))
        xy = centre + rng.uniform(-spread, spread, (n, 2))
        first = int(rng.integers(n)) if rng.random() < 0.7 else None
    ts = [LinearGaussianTarget(i, xy[i], rng.normal(0, 0.05, 2), np.eye(2), np.eye(2) * 1e-5) for i in range(n)]
    base = PlannerConfig(case=2, teb_radius_m=80.0, run_in_m=float(rng.choice([0.0, 300.0])))
    off = build_waypoint_list(ts, tk, config=base, first_id=first)
    on = build_waypoint_list(ts, tk, config=dataclasses.replace(base, reachable_rule=rule, reachable_dt_s=dt),
                             first_id=first)
    pts = [(tk.position_m[0], tk.position_m[1])] + [(p.e_m, p.n_m) for p in on.points]
    for j in range(2, len(pts)):  # point j-1 of the list is pts[j]
        a, b, prev = pts[j - 1], pts[j], pts[j - 2]
        heading = math.atan2(a[0] - prev[0], a[1] - prev[1])
        window = math.dist(a, b) / speed if rule == "leg" else dt
        assert _inside_trapezoid(a, heading, b, tk.v_min_m_s, tk.v_max_m_s, tk.omega_max_rad_s, window)
    if on.cut_reason == "reachable":
        assert on.n_points < off.n_points and on.n_points >= 1
    else:
        assert on.to_dict() == off.to_dict()
    return on.cut_reason, on.n_points


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(2, 14), st.sampled_from(["leg", "step"]), st.integers(2, 6),
       st.booleans())
def test_every_admitted_point_is_inside_and_off_is_unchanged_unless_cut(seed, n, rule, loads, line):
    _check(seed, n, rule, loads, line)


@pytest.mark.parametrize("rule", ["leg", "step"])
def test_the_random_cases_both_cut_and_admit(rule):
    out = [_check(seed, 8, rule, 4, line=seed % 2 == 0) for seed in range(30)]
    assert sum(c == "reachable" for c, _ in out) >= 3  # the rule bites
    assert sum(k >= 2 for _, k in out) >= 3  # and admits further points (the brute-force check then runs)


def test_default_is_off_and_the_scenario_sets_it():
    assert PlannerConfig().reachable_rule == "off"
    for name in ("paper", "paper_v1", "demo", "test"):
        assert PlannerConfig.from_scenario(load_scenario(name)).reachable_rule == "off"
    sc = load_scenario("paper", **{"mission.reachable_rule": "step", "mission.reachable_dt_s": 5.0})
    pc = PlannerConfig.from_scenario(sc)
    assert (pc.reachable_rule, pc.reachable_dt_s) == ("step", 5.0)
    with pytest.raises(ScenarioError):
        load_scenario("paper", **{"mission.reachable_rule": "always"})
    with pytest.raises(ValueError):
        PlannerConfig(reachable_rule="on")
    with pytest.raises(ValueError):
        PlannerConfig(reachable_dt_s=0.0)
