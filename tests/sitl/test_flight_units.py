"""The autopilots' building blocks without JSBSim: guidance maths against independent
computations, mission decoding and sequencing, the battery against its own integral."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contracts.scenario import load_scenario
from contracts.vehicle import MissionItem
from models.aircraft import drop_footprint, release_point, retardant_throw_m
from models.geo import LocalFrame
from sitl.autopilot.guidance import (
    G,
    MissionSequencer,
    decode_item_position,
    l1_lateral_accel,
    sqrt_controller,
)
from sitl.battery import Battery, BatteryConfig

FRAME = LocalFrame(-35.363262, 149.165237, 584.0)


def test_sqrt_controller_brakes_within_its_acceleration_limit():
    kp, a_max = 1.0, 2.5
    d = np.linspace(0.0, 200.0, 20001)
    v = np.array([sqrt_controller(x, kp, a_max) for x in d])
    assert np.all(np.diff(v) >= 0) and np.all(np.abs(np.diff(v)) <= 0.0101)  # monotone, continuous
    # a vehicle that follows v(d) towards the target decelerates at a = v dv/dd <= a_max
    decel = 0.5 * (v[1:] + v[:-1]) * np.diff(v) / np.diff(d)
    assert decel.max() <= a_max * 1.001
    assert sqrt_controller(-50.0, kp, a_max) == -sqrt_controller(50.0, kp, a_max)


def test_l1_is_zero_on_the_leg_and_turns_back_towards_it():
    args = (0.0, 0.0, 0.0, 1000.0, 300.0)  # leg from (0,0) to (0,1000), L1 = 300 m
    assert l1_lateral_accel(0.0, 100.0, 0.0, 50.0, *args[:4], args[4]) == pytest.approx(0.0, abs=1e-9)
    right = l1_lateral_accel(50.0, 100.0, 0.0, 50.0, *args[:4], args[4])  # 50 m east, flying north
    left = l1_lateral_accel(-50.0, 100.0, 0.0, 50.0, *args[:4], args[4])
    assert right < 0 < left and right == pytest.approx(-left)
    # L1 law: a = 2 V^2 sin(eta) / L1 with eta from the geometry, computed here independently
    ahead = math.sqrt(300.0**2 - 50.0**2)
    eta = math.atan2(-50.0, ahead)
    assert right == pytest.approx(2 * 50.0**2 * math.sin(eta) / 300.0, rel=1e-9)


def test_retardant_throw_matches_integrating_the_drag_law():
    v0, h, tau = 60.0, 120.0, 1.2
    t_fall = math.sqrt(2 * h / G)
    sol = solve_ivp(lambda t, y: [y[1], -y[1] / tau], (0.0, t_fall), [0.0, v0], rtol=1e-10, atol=1e-10)
    assert retardant_throw_m(v0, h, tau) == pytest.approx(sol.y[0, -1], rel=1e-6)
    assert retardant_throw_m(v0, 0.0) == 0.0


def test_drop_footprint_lies_ahead_along_the_track():
    fp = drop_footprint(100.0, 200.0, 120.0, 30.0, 30.0 * math.sqrt(3.0), 120.0, 40.0)  # track 30 deg
    assert math.degrees(fp.heading_rad) == pytest.approx(30.0)
    ahead = np.array([fp.center_e_m - 100.0, fp.center_n_m - 200.0])
    assert np.linalg.norm(ahead) == pytest.approx(retardant_throw_m(60.0, 120.0))
    assert math.degrees(math.atan2(ahead[0], ahead[1])) == pytest.approx(30.0)
    # the footprint is long along the track and narrow across it
    along = np.array([math.sin(fp.heading_rad), math.cos(fp.heading_rad)])
    across = np.array([along[1], -along[0]])
    c = np.array([fp.center_e_m, fp.center_n_m])
    assert fp.contains(c + 55.0 * along)[0] and not fp.contains(c + 65.0 * along)[0]
    assert fp.contains(c + 18.0 * across)[0] and not fp.contains(c + 22.0 * across)[0]


def test_release_point_puts_the_footprint_on_the_target():
    track = math.radians(250.0)
    v, h = 62.0, 110.0
    e, n = release_point(300.0, 400.0, track, v, h)
    fp = drop_footprint(e, n, h, v * math.sin(track), v * math.cos(track), 120.0, 40.0)
    assert (fp.center_e_m, fp.center_n_m) == pytest.approx((300.0, 400.0), abs=1e-9)


def _item(cmd, e=0.0, n=0.0, z=0.0, frame=6, seq=1, **kw):
    if e == 0.0 and n == 0.0:
        x = y = 0
    else:
        lat, lon, _ = FRAME.to_latlon(e, n)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
    return MissionItem(seq=seq, command=cmd, frame=frame, x=x, y=y, z=z, **kw)


def test_mission_item_positions_decode_to_enu():
    t = decode_item_position(_item(16, 120.0, -80.0, 30.0), FRAME)
    assert (t.e_m, t.n_m, t.alt_m) == pytest.approx((120.0, -80.0, 30.0), abs=0.02)  # 1e-7 deg ~ 1 cm
    t = decode_item_position(_item(16, 120.0, -80.0, 614.0, frame=5), FRAME)  # AMSL
    assert t.alt_m == pytest.approx(30.0)
    t = decode_item_position(_item(17, 0.0, 0.0, 0.0), FRAME)
    assert t.e_m is None and t.n_m is None and t.alt_m is None  # "here, at this altitude"


class _Recorder(MissionSequencer):
    def __init__(self):
        super().__init__(FRAME)
        self.log = []

    def _start_nav(self, seq, item):
        self.log.append(("nav", seq))

    def _run_do(self, seq, item):
        self.log.append(("do", seq))

    def _mission_complete(self):
        self.log.append(("complete", -1))


def test_sequencer_skips_home_runs_do_items_in_order_and_completes():
    m = _Recorder()
    items = [_item(16, seq=0), _item(22, z=10.0, seq=1), _item(178, seq=2), _item(183, seq=3), _item(16, 5.0, 5.0,
                                                                                                   seq=4)]
    m.set_mission(items)
    assert m.mission_start()
    assert m.log == [("nav", 1)]
    m.nav_done()
    assert m.log == [("nav", 1), ("do", 2), ("do", 3), ("nav", 4)]
    m.nav_done()
    assert m.log[-1] == ("complete", -1)
    reached = [e.seq for e in m.events if e.kind == "item_reached"]
    assert reached == [1, 2, 3, 4]
    assert m.set_current(7) != 0 and m.set_current(2) == 0


def test_clearing_the_mission_while_running_completes_it_without_flying_home():
    m = _Recorder()
    m.set_mission([_item(16, seq=0), _item(16, 5.0, 5.0, seq=1)])
    m.mission_start()
    m.set_mission([_item(16, seq=0)])  # MAVSDK's "clear" on ArduPilot uploads home only
    assert m.log == [("nav", 1), ("complete", -1)]


def test_battery_drains_as_its_integral_and_reports_time_left():
    cfg = BatteryConfig(endurance_s=1000.0, nominal_throttle=0.4, exponent=1.5)
    b = Battery(cfg)
    dt, thr = 0.025, 0.5
    low = [b.step(dt, thr, armed=True) for _ in range(4000)]  # 100 s
    expected = 1.0 - 100.0 / 1000.0 * (thr / 0.4) ** 1.5
    assert b.fraction == pytest.approx(expected, rel=1e-9)
    assert not any(low)
    b.step(1.0, thr, armed=False)
    assert b.fraction == pytest.approx(expected, rel=1e-9)  # disarmed: no draw
    b2 = Battery(cfg)
    for _ in range(int(600 / 0.1)):
        b2.step(0.1, 0.4, armed=True)  # nominal power: lasts endurance_s
    assert b2.time_left_s == pytest.approx(400.0, rel=1e-6)
    assert b2.current_a == pytest.approx(cfg.capacity_mah / 1000 * 3600 / cfg.endurance_s)
    assert cfg.cells * cfg.cell_empty_v < b2.voltage_v < cfg.cells * cfg.cell_full_v
    flags = [b2.step(1.0, 0.4, armed=True) for _ in range(400)]
    assert sum(flags) == 1 and b2.remaining_pct == 0


def test_scenario_rates_must_divide():
    sc = load_scenario("test")
    assert sc.sim.jsbsim_rate_hz % sc.sim.autopilot_rate_hz == 0
