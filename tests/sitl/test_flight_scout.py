"""Scout flight with real JSBSim (F450) and our copter autopilot: takeoff/hold, GUIDED goto,
AUTO square mission, RTL and LAND. Claims are checked on the flown trajectory (sampled from
the vehicle's state), not on the autopilot's own "reached" flags."""

from __future__ import annotations

import numpy as np
import pytest
from mission_items import wp as _wp

from contracts.scenario import load_scenario
from contracts.vehicle import CopterMode, MavResult
from models.geo import LocalFrame
from sitl.vehicle_api import SimVehicle
from sitl.vehicles import ScoutVehicle

pytest.importorskip("jsbsim")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("test")


def _fly(v, t_end_s, dt_s=0.25, until=None):
    """Step to ``t_end_s`` sampling (t, e, n, u); stop early when ``until(v)`` is true."""
    rows = []
    t = v.t_s
    while t < t_end_s:
        t = min(t + dt_s, t_end_s)
        v.step_to(t)
        rows.append((v.t_s, *v.position_enu_m))
        if until is not None and until(v):
            break
    return np.array(rows)


def test_scout_satisfies_the_vehicle_contract(scenario):
    v = ScoutVehicle(1, scenario, (20.0, 30.0, 0.0))
    assert isinstance(v, SimVehicle)
    assert v.kind == "scout" and v.mav_type == 2 and v.loads_remaining == 0
    e, n, u = v.position_enu_m
    assert (e, n) == pytest.approx((20.0, 30.0), abs=0.01)
    # lat/lon agree with the geo module's conversion of the same ENU point
    lat, lon, _ = LocalFrame.from_site(scenario.site).to_latlon(20.0, 30.0)
    assert v.lat_deg == pytest.approx(lat, abs=1e-8) and v.lon_deg == pytest.approx(lon, abs=1e-8)
    assert v.landed_state == 1 and not v.armed and v.battery_remaining_pct == 100


@pytest.mark.parametrize("wind_m_s", [0.0, 8.0])
def test_takeoff_to_30m_and_hold_within_2m(scenario, wind_m_s):
    v = ScoutVehicle(1, scenario, (50.0, 50.0, 0.0))
    if wind_m_s:  # steady wind from the south-west plus JSBSim's MIL-spec turbulence
        ft = 0.3048
        v.fdm["atmosphere/wind-north-fps"] = wind_m_s / ft
        v.fdm["atmosphere/wind-east-fps"] = 0.5 * wind_m_s / ft
        v.fdm["atmosphere/turb-type"] = 3
        v.fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = 15.0 / ft
        v.fdm["atmosphere/turbulence/milspec/severity"] = 4
    assert v.takeoff(30.0) == MavResult.FAILED  # not armed, not GUIDED
    assert v.set_mode(CopterMode.GUIDED) == MavResult.ACCEPTED
    assert v.arm(True) == MavResult.ACCEPTED and v.armed
    assert v.takeoff(30.0) == MavResult.ACCEPTED
    _fly(v, 3.0)
    assert v.set_mode(CopterMode.GUIDED) == MavResult.ACCEPTED  # re-selecting GUIDED keeps the climb
    climb = _fly(v, 25.0)
    assert climb[-1, 3] == pytest.approx(30.0, abs=2.0)
    hold = _fly(v, 45.0)
    err = np.hypot(np.hypot(hold[:, 1] - 50.0, hold[:, 2] - 50.0), hold[:, 3] - 30.0)
    assert err.max() < 2.0, f"max hold error {err.max():.2f} m"
    assert v.landed_state == 2
    assert v.battery_remaining_pct < 100 and v.battery_time_left_s > 0


def test_guided_goto_then_land(scenario):
    v = ScoutVehicle(1, scenario, (0.0, 0.0, 0.0))
    v.set_mode(CopterMode.GUIDED)
    v.arm(True)
    v.takeoff(20.0)
    states = []
    _fly(v, 12.0, until=lambda x: states.append(x.landed_state))
    assert states[0] == 3 and states[-1] == 2  # MAV_LANDED_STATE: TAKEOFF, then IN_AIR
    assert v.goto(60.0, -40.0, 25.0) == MavResult.ACCEPTED
    tr = _fly(v, 40.0)
    assert np.hypot(tr[-1, 1] - 60.0, tr[-1, 2] + 40.0) < 1.0 and abs(tr[-1, 3] - 25.0) < 1.0
    speed = np.hypot(np.diff(tr[:, 1]), np.diff(tr[:, 2])) / np.diff(tr[:, 0])
    assert speed.max() <= scenario.scouts.cruise_speed_m_s * 1.1
    v.pop_events()
    assert v.set_mode(CopterMode.LAND) == MavResult.ACCEPTED
    states = []
    tr = _fly(v, 120.0, until=lambda x: states.append(x.landed_state) or not x.armed)
    assert 4 in states  # LANDING on the way down
    assert not v.armed and v.landed_state == 1
    assert v.relative_alt_m < 0.5
    assert np.hypot(tr[-1, 1] - 60.0, tr[-1, 2] + 40.0) < 1.5
    assert "landed" in [e.kind for e in v.pop_events()]


def test_auto_square_mission_passes_within_3m_of_each_corner(scenario):
    frame = LocalFrame.from_site(scenario.site)
    v = ScoutVehicle(1, scenario, (100.0, 100.0, 0.0))
    corners = [(140.0, 100.0), (140.0, 140.0), (100.0, 140.0), (100.0, 100.0)]
    items = [_wp(frame, 0, 16, 100.0, 100.0, 0.0), _wp(frame, 1, 22, alt=30.0)]
    items += [_wp(frame, 2 + i, 16, e, n, 30.0) for i, (e, n) in enumerate(corners)]
    items.append(_wp(frame, 6, 178, param2=8.0))  # DO_CHANGE_SPEED: runs in sequence
    items.append(_wp(frame, 7, 17, 120.0, 120.0, 30.0))  # LOITER_UNLIM in the middle
    v.set_mission(items)
    assert v.set_mode(CopterMode.AUTO) == MavResult.ACCEPTED
    assert v.arm(True) == MavResult.ACCEPTED
    events = []
    tr = _fly(v, 120.0, until=lambda x: (events.extend(x.pop_events()) or x.mission_current_seq == 7))
    tr = np.vstack([tr, _fly(v, v.t_s + 8.0)])
    for e, n in corners:
        d = np.hypot(np.hypot(tr[:, 1] - e, tr[:, 2] - n), tr[:, 3] - 30.0).min()
        assert d < 3.0, f"closest approach to corner ({e}, {n}) was {d:.2f} m"
    reached = [ev.seq for ev in events if ev.kind == "item_reached"]
    assert reached[:6] == [1, 2, 3, 4, 5, 6]
    assert np.hypot(tr[-1, 1] - 120.0, tr[-1, 2] - 120.0) < 3.0  # loitering at item 7
    assert v.params["WPNAV_SPEED"] == pytest.approx(scenario.scouts.cruise_speed_m_s * 100)
    assert v.ap.speed_m_s == pytest.approx(8.0)


def test_rtl_returns_home_and_lands(scenario):
    v = ScoutVehicle(1, scenario, (30.0, 30.0, 0.0))
    v.set_mode(CopterMode.GUIDED)
    v.arm(True)
    v.takeoff(20.0)
    _fly(v, 10.0)
    v.goto(90.0, 60.0, 20.0)
    _fly(v, 30.0)
    assert v.set_param("RTL_ALT", 3000.0)
    assert v.set_mode(CopterMode.RTL) == MavResult.ACCEPTED
    tr = _fly(v, 200.0, until=lambda x: not x.armed)
    assert tr[:, 3].max() > 29.0  # climbed to RTL_ALT first
    assert not v.armed and np.hypot(tr[-1, 1] - 30.0, tr[-1, 2] - 30.0) < 1.5


def test_auto_mission_from_takeoff_to_landing(scenario):
    """A whole scout sortie in AUTO: take off, survey legs at speed, land at the mission's end."""
    frame = LocalFrame.from_site(scenario.site)
    v = ScoutVehicle(1, scenario, (0.0, 0.0, 0.0))
    legs = [(0.0, 150.0), (40.0, 150.0), (40.0, 0.0), (80.0, 0.0), (80.0, 150.0)]
    items = [_wp(frame, 0, 16, 0.0, 0.0, 0.0), _wp(frame, 1, 22, alt=40.0)]
    items += [_wp(frame, 2 + i, 16, e, n, 40.0) for i, (e, n) in enumerate(legs)]
    items.append(_wp(frame, 7, 21, 80.0, 160.0, 0.0))
    v.set_mission(items)
    v.set_mode(CopterMode.AUTO)
    v.arm(True)
    events = []
    tr = _fly(v, 400.0, until=lambda x: events.extend(x.pop_events()) or (x.t_s > 5 and not x.armed))
    for e, n in legs:
        assert np.hypot(np.hypot(tr[:, 1] - e, tr[:, 2] - n), tr[:, 3] - 40.0).min() < 3.0
    assert not v.armed and np.hypot(tr[-1, 1] - 80.0, tr[-1, 2] - 160.0) < 1.5
    assert [e.seq for e in events if e.kind == "item_reached"] == list(range(1, 8))
    assert v.battery_remaining_pct < 100


def test_mission_set_current_jumps_and_yaw_behavior_0_keeps_heading(scenario):
    frame = LocalFrame.from_site(scenario.site)
    v = ScoutVehicle(1, scenario, (0.0, 0.0, 0.0), heading_deg=30.0)
    assert v.set_param("WP_YAW_BEHAVIOR", 0.0)
    pts = [(0.0, 60.0), (60.0, 60.0), (60.0, 0.0)]
    items = [_wp(frame, 0, 16, 0.0, 0.0, 0.0), _wp(frame, 1, 22, alt=15.0)]
    items += [_wp(frame, 2 + i, 16, e, n, 15.0) for i, (e, n) in enumerate(pts)]
    v.set_mission(items)
    v.set_mode(CopterMode.AUTO)
    v.arm(True)
    heading = []
    tr = _fly(v, 60.0, until=lambda x: heading.append(x.heading_deg) or x.mission_current_seq == 3)
    assert v.mission_current_seq == 3
    assert v.set_mission_current(4) == MavResult.ACCEPTED  # skip (60, 60)
    assert v.set_mission_current(99) == MavResult.DENIED
    tr = np.vstack([tr, _fly(v, v.t_s + 25.0, until=lambda x: heading.append(x.heading_deg) or False)])
    assert np.hypot(tr[:, 1] - 60.0, tr[:, 2] - 60.0).min() > 20.0
    assert np.hypot(tr[-1, 1] - 60.0, tr[-1, 2] - 0.0) < 2.0
    assert max(abs((h - 30.0 + 180.0) % 360.0 - 180.0) for h in heading) < 2.0
