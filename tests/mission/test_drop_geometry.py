"""Tanker-mission geometry against independent computations: the sortie's items, staging points
and the release estimate from a scripted GLOBAL_POSITION_INT (through the mirror's ``apply``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scripted_messages import VehicleScript, bank_limited_radius_m, fallen_throw_m

from contracts.scenario import load_scenario
from contracts.vehicle import DROP_SERVO_CHANNEL, MAV_CMD_DO_SET_SERVO, MAV_CMD_NAV_WAYPOINT
from mission.drop_geometry import loiter_lap_s, release_estimate, sortie_mission, staging_point, tanker_turn_radius_m
from mission.vehicle_state import VehicleState
from models.geo import LocalFrame
from planner.types import DropPoint


def test_turn_radius_and_loiter_lap_are_the_coordinated_turn():
    tks = load_scenario("test").tankers
    r = bank_limited_radius_m(tks)
    assert tanker_turn_radius_m(tks) == pytest.approx(r)
    assert loiter_lap_s(tks) == pytest.approx(2 * math.pi * r / tks.cruise_speed_m_s)


def test_sortie_mission_flies_each_point_down_its_run_in_and_releases_one_throw_early():
    sc = load_scenario("test")
    frame = LocalFrame.from_site(sc.site)
    tks = sc.tankers
    pts = [DropPoint(e_m=120.0, n_m=80.0, track_ids=(3,), arrival_bound_s=100.0, teb=0.5, heading_rad=math.radians(35)),
           DropPoint(e_m=60.0, n_m=200.0, track_ids=(4,), arrival_bound_s=150.0, teb=0.6,
                     heading_rad=math.radians(250))]
    sortie = sortie_mission(frame, sc, (-3000.0, 0.0, 0.0), pts)
    items = sortie.items
    assert [it.seq for it in items] == list(range(len(items))) and items[1].current == 1
    home = frame.to_enu(items[0].x * 1e-7, items[0].y * 1e-7)
    assert home[:2] == (pytest.approx(sc.site.airbase_e_m, abs=0.02), pytest.approx(sc.site.airbase_n_m, abs=0.02))
    servo = [it.seq for it in items if it.command == MAV_CMD_DO_SET_SERVO]
    assert sortie.releases == servo and all(items[s].param1 == DROP_SERVO_CHANNEL for s in servo)
    assert items[-1].command == MAV_CMD_DO_SET_SERVO  # no last waypoint: the AUTO mission ends at the last drop

    throw = fallen_throw_m(tks.cruise_speed_m_s, tks.altitude_m)
    first = 1
    for p, rel, line in zip(pts, servo, sortie.release_lines):
        u = np.array([math.sin(p.heading_rad), math.cos(p.heading_rad)])
        aim = np.array([p.e_m, p.n_m])
        wps = [np.array(frame.to_enu(it.x * 1e-7, it.y * 1e-7)[:2]) for it in items[first:rel]]
        assert all(it.command == MAV_CMD_NAV_WAYPOINT and it.z == tks.altitude_m for it in items[first:rel])
        back = [float(-(w - aim) @ u) for w in wps]  # distance before the aim, along the run
        across = [float((w - aim) @ np.array([u[1], -u[0]])) for w in wps]
        assert back == pytest.approx([tks.run_in_m, tks.run_in_m * 3.5 / 6, tks.run_in_m * 1.5 / 6, throw], abs=0.1)
        assert across == pytest.approx([0.0] * 4, abs=0.03)
        assert items[rel - 1].param2 == pytest.approx(3.0)  # the release waypoint's small acceptance radius
        assert line[:2] == pytest.approx(tuple(aim - throw * u), abs=0.1)
        assert line[2:] == pytest.approx(tuple(u))
        first = rel + 1


@pytest.mark.parametrize("name", ["test", "demo"])
def test_staging_points_lie_towards_the_airbase_beyond_the_run_in_and_the_loiter(name):
    sc = load_scenario(name)
    tks, w, h = sc.tankers, sc.map.width_m, sc.map.height_m
    n = tks.count
    centre = np.array([w / 2, h / 2])
    to_base = np.array([sc.site.airbase_e_m, sc.site.airbase_n_m]) - centre
    base = math.atan2(to_base[0], to_base[1])
    r = bank_limited_radius_m(tks)
    hold = max(600.0, 10.0 * math.ceil(1.15 * r / 10.0))  # WP_LOITER_RAD as the SITL sets it
    dist = tks.run_in_m + hold + 2 * r + math.hypot(w, h) / 2
    for k in range(n):
        ang = base + math.radians(20.0) * (k - (n - 1) / 2)
        want = centre + dist * np.array([math.sin(ang), math.cos(ang)])
        assert staging_point(sc, k, n) == pytest.approx(tuple(want), abs=1e-6)


def test_release_estimate_from_a_scripted_position_report():
    """The tanker flies a release line at heading 30 degrees, crabbing 2 m/s to the right; its last
    GLOBAL_POSITION_INT (time_boot_ms 250000) is 1.2 s short of the line: the release is that
    report carried on along its velocity to the line, the footprint one throw further along track."""
    sc = load_scenario("test")
    frame = LocalFrame.from_site(sc.site)
    h = math.radians(30.0)
    u, right = np.array([math.sin(h), math.cos(h)]), np.array([math.cos(h), -math.sin(h)])
    line_pt = np.array([400.0, -150.0])
    vel = 58.0 * u + 2.0 * right
    report = line_pt - 1.2 * 58.0 * u + 5.0 * right
    v = VehicleState(sysid=2, frame=frame)
    script = VehicleScript(2, frame, tanker=True)
    for msg in (script.heartbeat(), script.position(250.0, *report, 118.0, ve_m_s=vel[0], vn_m_s=vel[1])):
        v.apply(msg)
    got = release_estimate(v, (*line_pt, *u), sc.tankers)
    crossing = report + 1.2 * vel
    assert (got["release_e_m"], got["release_n_m"]) == pytest.approx(tuple(crossing), abs=0.05)
    assert got["release_t_s"] == pytest.approx(251.2, abs=1e-3)
    gs = float(np.hypot(*vel))
    fp = crossing + fallen_throw_m(gs, 118.0) * vel / gs
    assert (got["footprint_e_m"], got["footprint_n_m"]) == pytest.approx(tuple(fp), abs=0.15)
    assert got["footprint_heading_deg"] == pytest.approx(math.degrees(math.atan2(vel[0], vel[1])), abs=0.01)

    # not on a release line it is flying (the line is 40 s away): the report is kept as it is
    far = release_estimate(v, (*(line_pt + 40 * 58.0 * u), *u), sc.tankers)
    assert (far["release_e_m"], far["release_n_m"], far["release_t_s"]) == (v.e_m, v.n_m, 250.0)
