"""Pieces of the mission loop checked against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE
from mission.drop_geometry import drop_run, mission_items, release_estimate
from mission.explore_legs import SweepPlan
from models.aircraft import retardant_throw_m as release_lead_m
from models.geo import LocalFrame
from planner.types import DropPoint


def test_release_lead_matches_a_numerical_fall_with_drag():
    """Integrate the same model (free fall, horizontal speed decaying with tau) step by step."""
    v0, h, tau, dt = 60.0, 120.0, 1.2, 1e-4
    x = z = 0.0
    vx = v0
    vz = 0.0
    while z < h:
        x += vx * dt
        vx -= vx / tau * dt
        vz += 9.80665 * dt
        z += vz * dt
    assert release_lead_m(v0, h, tau) == pytest.approx(x, rel=1e-3)


def test_drop_run_puts_entries_and_release_on_the_planned_line():
    pts = [DropPoint(e_m=100.0, n_m=200.0, track_ids=(1,), arrival_bound_s=30.0, teb=0.5,
                     heading_rad=math.radians(60)),
           DropPoint(e_m=400.0, n_m=-50.0, track_ids=(2, 3), arrival_bound_s=60.0, teb=0.7,
                     heading_rad=math.radians(200))]
    wps, rel = drop_run((0.0, 0.0, 0.0), pts, run_in_m=2400.0, lead_m=66.0)
    assert len(rel) == 2 and rel[-1] == len(wps) - 1
    start = 0
    for p, r in zip(pts, rel):
        u = np.array([math.sin(p.heading_rad), math.cos(p.heading_rad)])
        aim = np.array([p.e_m, p.n_m])
        seg = np.array(wps[start:r + 1])
        d = seg - aim
        along, cross = d @ u, d @ np.array([u[1], -u[0]])
        assert np.allclose(cross, 0.0, atol=1e-9)  # every run-in waypoint on the line through the aim
        assert along[-1] == pytest.approx(-66.0)  # release one throw before the aim
        assert np.all(np.diff(along) > 0)  # flown towards the aim, in order
        assert -along[0] == pytest.approx(2400.0)  # the planner's run-in starts here
        start = r + 1


def test_mission_items_follow_ardupilot_conventions():
    frame = LocalFrame(-35.0, 149.0, 584.0)
    wps = [(0.0, 0.0), (100.0, 0.0), (200.0, 0.0), (300.0, 50.0)]
    items, releases = mission_items(frame, (-500.0, 20.0), wps, [2, 3], alt_m=120.0, end_en=(0.0, -900.0))
    assert [it.seq for it in items] == list(range(len(items)))
    assert sum(it.current for it in items) == 1 and items[1].current == 1
    lat0, lon0, _ = frame.to_latlon(-500.0, 20.0)
    assert (items[0].command, items[0].x, items[0].y) == (16, round(lat0 * 1e7), round(lon0 * 1e7))  # home
    assert releases == [4, 6]
    for r in releases:
        rel_wp, servo = items[r - 1], items[r]
        assert rel_wp.command == 16 and 0 < rel_wp.param2 <= 5.0  # tight acceptance: the finish line triggers
        assert (servo.command, servo.param1, servo.param2) == (183, DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE)
    e, n, _ = frame.to_enu(items[-1].x * 1e-7, items[-1].y * 1e-7)
    assert (e, n) == (pytest.approx(0.0, abs=0.02), pytest.approx(-900.0, abs=0.02))


@pytest.mark.parametrize("scenario", ["test", "demo"])
def test_explore_legs_cover_every_cell_of_each_chunk(scenario):
    """Fly the legs (straight lines at scout speed) and check, cell by cell, that the camera's
    policy-level FOV box passed over every cell of the map within one loop of every chunk."""
    sc = load_scenario(scenario)
    n = sc.scouts.count
    plan = SweepPlan.from_scenario(sc, n)
    cell = sc.map.cell_size_m
    seen = np.zeros((sc.map.height_cells, sc.map.width_cells), dtype=bool)
    half = sc.scouts.fov_cells // 2
    for k in range(n):
        pos = plan._xy(k, 0)
        for _ in range(10_000):
            loops = len(plan.loops[k])
            end = np.array(plan.next_leg(k, pos, t_s=1.0))
            for s in np.linspace(0.0, 1.0, 50):
                ix, iy = ((pos + s * (end - pos)) // cell).astype(int)
                seen[max(iy - half, 0):iy + half + 1, max(ix - half, 0):ix + half + 1] = True
            pos = end
            if len(plan.loops[k]) > loops:
                break
        assert plan.loops[k], "chunk never completed"
    assert seen.all()
    assert plan.all_covered_since(0.0) and not plan.all_covered_since(0.5)


def test_release_estimate_moves_the_last_report_onto_the_release_line():
    """The tanker reported its position 0.3 s before crossing the release waypoint's finish line:
    the estimate is the crossing (position and time), the footprint one throw further on."""
    from types import SimpleNamespace

    sc = load_scenario("test")
    h = math.radians(70.0)
    u = np.array([math.sin(h), math.cos(h)])
    rel = np.array([300.0, 200.0])
    speed = 60.0
    vel = speed * np.array([math.sin(h + 0.05), math.cos(h + 0.05)])  # slightly off the line's heading
    closing = float(vel @ u)
    p = rel - 0.3 * closing * u + 4.0 * np.array([u[1], -u[0]])  # 4 m right of the line, 0.3 s to go
    v = SimpleNamespace(e_m=p[0], n_m=p[1], ve_m_s=vel[0], vn_m_s=vel[1], position_t_s=100.0, u_m=120.0,
                        heading_deg=70.0)
    got = release_estimate(v, (*rel, *u), sc.tankers)
    crossing = p + vel * 0.3
    assert (got["release_e_m"], got["release_n_m"]) == pytest.approx(tuple(crossing), abs=1e-6)
    assert got["release_t_s"] == pytest.approx(100.3)
    assert (np.array([got["release_e_m"], got["release_n_m"]]) - rel) @ u == pytest.approx(0.0, abs=1e-6)
    throw = release_lead_m(speed, 120.0)
    fp = crossing + throw * vel / speed
    assert (got["footprint_e_m"], got["footprint_n_m"]) == pytest.approx(tuple(fp), abs=1e-6)
    # a report far from the line (not the line being flown) is kept as it is
    far = release_estimate(v, (rel[0] + 2000 * u[0], rel[1] + 2000 * u[1], *u), sc.tankers)
    assert (far["release_e_m"], far["release_n_m"]) == pytest.approx((p[0], p[1]))


@pytest.mark.parametrize("ccw", [True, False])
def test_pose_along_turn_matches_integrated_circle_flight(ccw):
    """The planner's start pose: flown on along the loiter circle (Euler-integrated here)."""
    from mission.planning import pose_along_turn

    centre, r, speed, dt_s = np.array([1000.0, -500.0]), 600.0, 60.0, 7.0
    ang = math.radians(30.0)
    p = centre + r * np.array([math.cos(ang), math.sin(ang)])
    sgn = 1.0 if ccw else -1.0
    tangent = sgn * np.array([-math.sin(ang), math.cos(ang)])
    vel = speed * tangent
    e, n, h = pose_along_turn(p[0], p[1], vel[0], vel[1], centre, dt_s)
    q, v = p.copy(), vel.copy()
    steps = 20000
    for _ in range(steps):  # centripetal acceleration v^2 / r towards the centre
        acc = -(q - centre) / np.linalg.norm(q - centre) * speed ** 2 / r
        v = v + acc * dt_s / steps
        v *= speed / np.linalg.norm(v)
        q = q + v * dt_s / steps
    assert math.hypot(e - q[0], n - q[1]) < 1.0
    assert abs((h - math.atan2(v[0], v[1]) + math.pi) % (2 * math.pi) - math.pi) < 1e-2
