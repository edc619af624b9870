"""Tanker flight with real JSBSim (adapted C130) and our plane autopilot: holding pattern,
a 4-waypoint AUTO mission with return, GUIDED, and retardant drops applied to the fire world.
Claims are checked on the flown trajectory, on JSBSim's own mass, and on a twin FireWorld."""

from __future__ import annotations

import math

import numpy as np
import pytest
from mission_items import wp as _wp

from contracts.scenario import load_scenario
from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE, MavResult, PlaneMode
from models.aircraft import holding_radius_m, retardant_throw_m
from models.geo import LocalFrame
from models.world import FireWorld
from sitl.vehicle_api import SimVehicle
from sitl.vehicles import TankerVehicle, make_team

pytest.importorskip("jsbsim")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("test")


def _fly(v, t_end_s, dt_s=0.5, until=None, events=None):
    rows = []
    t = v.t_s
    while t < t_end_s:
        t = min(t + dt_s, t_end_s)
        v.step_to(t)
        rows.append((v.t_s, *v.position_enu_m, v.airspeed_m_s, v.attitude_rad[0]))
        if events is not None:
            events.extend(v.pop_events())
        if until is not None and until(v):
            break
    return np.array(rows)


def test_team_layout_and_holding_pattern(scenario):
    team = make_team(scenario)
    assert [v.sysid for v in team] == [1, 2] and [v.kind for v in team] == ["scout", "tanker"]
    tk = team[1]
    assert isinstance(tk, SimVehicle) and tk.mav_type == 1
    assert tk.armed and tk.landed_state == 2 and tk.custom_mode == PlaneMode.LOITER
    assert tk.loads_remaining == scenario.tankers.capacity_drops
    c = np.array([scenario.site.airbase_e_m, scenario.site.airbase_n_m])
    r = holding_radius_m(scenario.tankers.cruise_speed_m_s, scenario.tankers.bank_max_deg)
    tr = _fly(tk, 90.0)
    late = tr[tr[:, 0] > 40.0]
    radius = np.hypot(late[:, 1] - c[0], late[:, 2] - c[1])
    assert np.abs(radius - r).max() < 0.1 * r
    assert np.abs(late[:, 3] - scenario.tankers.altitude_m).max() < 15.0
    assert np.abs(late[:, 4] - scenario.tankers.cruise_speed_m_s).max() < 5.0
    assert np.degrees(np.abs(tr[:, 5])).max() <= scenario.tankers.bank_max_deg + 3.0


def test_four_waypoint_mission_passes_within_50m_and_returns(scenario):
    frame = LocalFrame.from_site(scenario.site)
    base = (scenario.site.airbase_e_m, scenario.site.airbase_n_m)
    # start heading north on the first leg's line, 1.5 km south of waypoint 1
    wps = [(0.0, 1500.0), (2000.0, 1500.0), (2000.0, -500.0), (0.0, -500.0)]
    v = TankerVehicle(2, scenario, (0.0, 0.0, 120.0), heading_deg=0.0)
    items = [_wp(frame, 0, 16, *base, 0.0)] + [_wp(frame, i + 1, 16, e, n, 120.0) for i, (e, n) in enumerate(wps)]
    v.set_mission(items)
    assert v.set_mode(PlaneMode.AUTO) == MavResult.ACCEPTED
    events = []
    tr = _fly(v, 400.0, events=events, until=lambda x: x.custom_mode == PlaneMode.RTL)
    for e, n in wps:
        d = np.hypot(tr[:, 1] - e, tr[:, 2] - n).min()
        assert d < 50.0, f"closest approach to ({e}, {n}) was {d:.0f} m"
    assert [ev.seq for ev in events if ev.kind == "item_reached"] == [1, 2, 3, 4]
    assert v.custom_mode == PlaneMode.RTL  # ArduPlane: mission end -> RTL
    # corners: at least the paper's omega_max = g tan(bank_max) / v at cruise (what the planner's
    # Dubins legs assume), and no more than the bank limit allows at v_min (it slows in turns)
    track = np.unwrap(np.arctan2(np.diff(tr[:, 1]), np.diff(tr[:, 2])))
    rate = np.abs(np.diff(track)) / np.diff(tr[1:, 0])
    tk = scenario.tankers
    g_tan = 9.80665 * math.tan(math.radians(tk.bank_max_deg))
    assert 0.9 * g_tan / tk.cruise_speed_m_s < rate.max() < 1.1 * g_tan / tk.v_min_m_s
    # ... and it comes back to circle the airbase
    tr = _fly(v, v.t_s + 200.0, until=lambda x: math.hypot(x.position_enu_m[0] - base[0],
                                                              x.position_enu_m[1] - base[1]) < 800.0)
    d_base = math.hypot(tr[-1, 1] - base[0], tr[-1, 2] - base[1])
    assert d_base < 800.0
    assert np.abs(tr[:, 3] - 120.0).max() < 20.0


def test_guided_goto_then_loiter_there(scenario):
    v = TankerVehicle(2, scenario, (0.0, 0.0, 120.0), heading_deg=90.0)
    assert v.goto(1000.0, 1000.0, 150.0) == MavResult.FAILED  # not in GUIDED
    assert v.set_mode(PlaneMode.GUIDED) == MavResult.ACCEPTED
    assert v.goto(1500.0, 1500.0, 150.0) == MavResult.ACCEPTED
    tr = _fly(v, 180.0)
    late = tr[tr[:, 0] > 120.0]
    r = np.hypot(late[:, 1] - 1500.0, late[:, 2] - 1500.0)
    assert np.abs(r - v.params["WP_LOITER_RAD"]).max() < 100.0
    assert abs(late[-1, 3] - 150.0) < 10.0


def _drop_mission(frame, fire_xy, throw_m, lead_m=900.0):
    """North-bound run: release point one throw short of the fire, then a far point for a miss."""
    fx, fy = fire_xy
    b = (fx, fy - throw_m)
    c = (fx, fy + 1500.0)
    return [
        _wp(frame, 0, 16, fx, fy - 5000.0, 0.0),
        _wp(frame, 1, 16, *b, 120.0, param2=10.0),
        _wp(frame, 2, 183, param1=DROP_SERVO_CHANNEL, param2=DROP_SERVO_PWM_RELEASE),
        _wp(frame, 3, 16, *c, 120.0),
        _wp(frame, 4, 183, param1=DROP_SERVO_CHANNEL, param2=DROP_SERVO_PWM_RELEASE),
        _wp(frame, 5, 183, param1=DROP_SERVO_CHANNEL, param2=1100.0),  # servo low: no release
    ]


def test_drop_over_fire_cuts_intensity_and_drop_elsewhere_does_not(scenario):
    frame = LocalFrame.from_site(scenario.site)
    world, twin = FireWorld(scenario), FireWorld(scenario)  # twin: same seed, never hit
    sid = world.alive_ids()[0]
    spot = world.spot(sid)
    v0 = scenario.tankers.cruise_speed_m_s
    throw = retardant_throw_m(v0, scenario.tankers.altitude_m)
    lead = 900.0
    t_run = (lead - throw) / v0  # ~ time to the release point
    fire_xy = (spot.x_m + spot.vx_m_s * t_run, spot.y_m + spot.vy_m_s * t_run)
    start = (fire_xy[0], fire_xy[1] - lead, 120.0)
    v = TankerVehicle(2, scenario, start, heading_deg=0.0)
    mass0 = v.mass_kg
    v.set_mission(_drop_mission(frame, fire_xy, throw))
    assert v.set_mode(PlaneMode.AUTO) == MavResult.ACCEPTED
    events = []
    _fly(v, 120.0, events=events, until=lambda x: x.custom_mode == PlaneMode.RTL)
    drops = [ev for ev in events if ev.kind == "drop"]
    assert len(drops) == 2  # the low-PWM servo item released nothing
    assert v.loads_remaining == scenario.tankers.capacity_drops - 2
    assert mass0 - v.mass_kg == pytest.approx(2 * scenario.tankers.load_mass_kg, rel=1e-6)
    hit, miss = drops
    assert hit.footprint.length_m == scenario.tankers.drop_length_m
    assert abs(math.degrees(hit.footprint.heading_rad)) < 10.0  # along the north-bound track
    # drop 1: over the fire
    world.advance_to(hit.t_s)
    twin.advance_to(hit.t_s)
    before = world.spot(sid).intensity_kw_m
    res = world.apply_drop(hit.footprint)
    assert sid in res.hit_ids
    c_min, c_max = scenario.fire.retardant_coefficient_min, scenario.fire.retardant_coefficient_max
    if sid in res.extinguished_ids:  # knocked below the prune threshold: out
        assert before * c_min < scenario.fire.prune_threshold_kw_m and sid not in world.alive_ids()
    else:
        after = world.spot(sid).intensity_kw_m
        assert before * c_min - 1e-9 <= after <= before * c_max + 1e-9
    assert twin.spot(sid).intensity_kw_m == pytest.approx(before, rel=1e-12)  # the twin is unhurt
    # drop 2: 1.5 km beyond the fire, outside the map: nothing changes relative to the twin's
    # history except what drop 1 did
    i_before = {k: world.spot(k).intensity_kw_m for k in world.alive_ids()}
    world.advance_to(miss.t_s)
    res2 = world.apply_drop(miss.footprint)
    assert res2.hit_ids == ()
    twin.advance_to(miss.t_s)
    for k in world.alive_ids():
        if k != sid:
            assert world.spot(k).intensity_kw_m == pytest.approx(twin.spot(k).intensity_kw_m, rel=1e-12)
    assert i_before  # sanity: there were live spots to compare


def test_drop_with_no_load_left_is_reported(scenario):
    sc = scenario.replace(**{"tankers.capacity_drops": 1})
    v = TankerVehicle(2, sc, (0.0, 0.0, 120.0), heading_deg=0.0)
    assert v.do_set_servo(DROP_SERVO_CHANNEL, 2000) == MavResult.ACCEPTED
    v.step_to(1.0)
    v.do_set_servo(DROP_SERVO_CHANNEL, 2000)
    v.step_to(2.0)
    ev = v.pop_events()
    assert [e.kind for e in ev].count("drop") == 1 and v.loads_remaining == 0
    assert any("no retardant" in e.text for e in ev)


def test_full_sortie_four_drops_then_rtl_and_reload(scenario):
    """Four runs over a line of targets, one load each, then home to reload."""
    sc = scenario.replace(**{"tankers.reload_time_s": 30.0})
    frame = LocalFrame.from_site(sc.site)
    base = (sc.site.airbase_e_m, sc.site.airbase_n_m)
    hold_m = holding_radius_m(sc.tankers.cruise_speed_m_s, sc.tankers.bank_max_deg)
    v = TankerVehicle(2, sc, (base[0], base[1] + hold_m, 120.0), heading_deg=90.0)
    items = [_wp(frame, 0, 16, *base, 0.0)]
    seq = 1
    for k in range(4):  # alternate east- and west-bound runs 3 km apart
        e0, e1 = (0.0, 3000.0) if k % 2 == 0 else (3000.0, 0.0)
        n = 400.0 * k
        items.append(_wp(frame, seq, 16, e0, n, 120.0))
        items.append(_wp(frame, seq + 1, 16, 1500.0, n, 120.0, param2=10.0))
        items.append(_wp(frame, seq + 2, 183, param1=DROP_SERVO_CHANNEL, param2=DROP_SERVO_PWM_RELEASE))
        items.append(_wp(frame, seq + 3, 16, e1, n, 120.0))
        seq += 4
    v.set_mission(items)
    v.set_mode(PlaneMode.AUTO)
    events = []
    _fly(v, 1500.0, events=events, until=lambda x: x.custom_mode == PlaneMode.RTL)
    drops = [e.footprint for e in events if e.kind == "drop"]
    assert len(drops) == 4 and v.loads_remaining == 0
    for k, fp in enumerate(drops):  # each release one throw past its drop point, on the run's line
        assert abs(fp.center_n_m - 400.0 * k) < 40.0
    _fly(v, v.t_s + 600.0, events=events, until=lambda x: x.loads_remaining == sc.tankers.capacity_drops)
    assert v.loads_remaining == sc.tankers.capacity_drops


@pytest.mark.slow
def test_demo_team_surveys_and_drops_on_the_demo_fires():
    """The whole demo team for ~6 sim-minutes: scouts fly AUTO lawnmower legs over the map while
    each tanker makes one drop run over a live fire; the world takes the drops."""
    from contracts.vehicle import CopterMode
    from models.aircraft import release_point

    sc = load_scenario("demo")
    frame = LocalFrame.from_site(sc.site)
    world = FireWorld(sc)
    team = make_team(sc)
    scouts = [v for v in team if v.kind == "scout"]
    tankers = [v for v in team if v.kind == "tanker"]
    alt = sc.scouts.altitude_m
    legs = {}
    for i, v in enumerate(scouts):  # three strips, 200 m apart
        e0 = 100.0 + 200.0 * i
        pts = [(e0, 50.0), (e0, 550.0), (e0 + 100.0, 550.0), (e0 + 100.0, 50.0)]
        legs[v.sysid] = pts
        items = [_wp(frame, 0, 16, 1.0, 1.0, 0.0), _wp(frame, 1, 22, alt=alt)]
        items += [_wp(frame, 2 + k, 16, e, n, alt) for k, (e, n) in enumerate(pts)]
        items.append(_wp(frame, 2 + len(pts), 20))
        v.set_mission(items)
        v.set_mode(CopterMode.AUTO)
        v.arm(True)
    targets = world.alive_ids()[:2]
    v0, h = sc.tankers.cruise_speed_m_s, sc.tankers.altitude_m
    for tk, sid in zip(tankers, targets):
        sp = world.spot(sid)
        # east-bound run along the target's row: the tankers come from the airbase in the west
        rel_e, rel_n = release_point(sp.x_m, sp.y_m, math.pi / 2, v0, h)
        items = [_wp(frame, 0, 16, sc.site.airbase_e_m, sc.site.airbase_n_m, 0.0),
                 _wp(frame, 1, 16, rel_e - 3000.0, rel_n, h),  # a long straight run-in
                 _wp(frame, 2, 16, rel_e, rel_n, h, param2=10.0),
                 _wp(frame, 3, 183, param1=DROP_SERVO_CHANNEL, param2=DROP_SERVO_PWM_RELEASE),
                 _wp(frame, 4, 16, rel_e + 1500.0, rel_n, h)]
        tk.set_mission(items)
        tk.set_mode(PlaneMode.AUTO)
    hits, tracks = [], {v.sysid: [] for v in scouts}
    t = 0.0
    while t < 400.0:
        t += 0.5
        for v in team:
            v.step_to(t)
        world.advance_to(t)
        for v in team:
            for ev in v.pop_events():
                if ev.kind == "drop":
                    hits.append(world.apply_drop(ev.footprint).hit_ids)
        for v in scouts:
            tracks[v.sysid].append(v.position_enu_m)
    assert not any(v.crashed for v in team)
    for v in scouts:
        tr = np.array(tracks[v.sysid])
        for e, n in legs[v.sysid]:
            assert np.hypot(np.hypot(tr[:, 0] - e, tr[:, 1] - n), tr[:, 2] - alt).min() < 3.0
        assert not v.armed  # RTL'd and landed at its launch point
    assert len(hits) == 2 and all(hits)


def test_loiter_time_item_circles_for_its_time_then_continues(scenario):
    frame = LocalFrame.from_site(scenario.site)
    v = TankerVehicle(2, scenario, (0.0, 0.0, 120.0), heading_deg=0.0)
    radius = v.params["WP_LOITER_RAD"]
    items = [_wp(frame, 0, 16, -700.0, 150.0, 0.0), _wp(frame, 1, 19, 0.0, 2000.0, 150.0, param1=60.0),
             _wp(frame, 2, 16, 3000.0, 2000.0, 150.0)]
    v.set_mission(items)
    v.set_mode(PlaneMode.AUTO)
    events = []
    tr = _fly(v, 400.0, events=events, until=lambda x: x.mission_current_seq == 2)
    reached = [e.t_s for e in events if e.kind == "item_reached" and e.seq == 1]
    assert reached
    r = np.hypot(tr[:, 1] - 0.0, tr[:, 2] - 2000.0)
    on = tr[np.abs(r - radius) < 0.2 * radius + 20.0, 0]
    assert reached[0] - on.min() == pytest.approx(60.0, abs=1.0)  # 60 s from reaching the circle
    assert abs(tr[-1, 3] - 150.0) < 10.0


def test_auto_entered_from_wings_level_flies_its_first_leg_from_here(scenario):
    frame = LocalFrame.from_site(scenario.site)
    v = TankerVehicle(2, scenario, (0.0, 0.0, 120.0), heading_deg=0.0)
    assert v.set_mode(PlaneMode.FBWA) == MavResult.ACCEPTED
    _fly(v, 10.0)
    v.set_mission([_wp(frame, 0, 16, -700.0, 150.0, 0.0), _wp(frame, 1, 16, 1500.0, 3000.0, 120.0)])
    assert v.set_mode(PlaneMode.AUTO) == MavResult.ACCEPTED
    tr = _fly(v, 200.0, until=lambda x: x.custom_mode == PlaneMode.RTL)
    assert np.hypot(tr[:, 1] - 1500.0, tr[:, 2] - 3000.0).min() < 50.0


@pytest.mark.parametrize("bank_deg, params", [(40.0, None), (30.0, None), (40.0, {"LIM_ROLL_CD": 2500.0})])
def test_bank_limit_comes_from_the_scenario_unless_the_param_is_set(bank_deg, params):
    """A GUIDED target behind the tanker: it turns at the bank limit, which is the scenario's
    ``bank_max_deg`` (LIM_ROLL_CD), or LIM_ROLL_CD when given; the sustained turn rate is
    ``g tan(bank) / v`` (what the planner's turn radius assumes)."""
    import dataclasses

    sc = load_scenario("test")
    sc = dataclasses.replace(sc, tankers=dataclasses.replace(sc.tankers, bank_max_deg=bank_deg))
    v = TankerVehicle(2, sc, (0.0, 0.0, 120.0), heading_deg=0.0, params=params)
    limit = (params or {}).get("LIM_ROLL_CD", bank_deg * 100.0) / 100.0
    assert v.params["LIM_ROLL_CD"] == pytest.approx(limit * 100.0)
    assert v.set_mode(PlaneMode.GUIDED) == MavResult.ACCEPTED
    assert v.goto(300.0, -6000.0, 120.0) == MavResult.ACCEPTED  # behind and a little right: a long turn
    tr = _fly(v, 25.0, dt_s=0.25)
    roll = np.degrees(np.abs(tr[:, 5]))
    assert limit - 3.0 < roll.max() <= limit + 3.0
    track = np.unwrap(np.arctan2(np.diff(tr[:, 1]), np.diff(tr[:, 2])))
    rate = np.abs(np.diff(track)) / np.diff(tr[1:, 0])
    steady = np.median(rate[(tr[2:, 0] > 8.0) & (tr[2:, 0] < 18.0)])
    want = 9.80665 * math.tan(math.radians(limit)) / sc.tankers.cruise_speed_m_s
    assert steady == pytest.approx(want, rel=0.2)
