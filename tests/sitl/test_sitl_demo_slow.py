"""Slow: the whole demo team (3 JSBSim scouts + 2 tankers) over MAVLink, scouts sweeping the map
in AUTO until the referee says every fire has been seen (``make test-slow``)."""

from __future__ import annotations

import time

import pytest
from mavclient import Client, SitlThread, free_port

from contracts.dialect import mavlink as mav
from contracts.scenario import load_scenario
from contracts.vehicle import CopterMode, MissionItem
from sitl.runner import RunnerConfig, SitlRunner

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


def _sweep(frame, sysid: int, sc) -> list[MissionItem]:
    """A horizontal sweep of one third of the map per scout, lanes one footprint apart."""
    alt = sc.scouts.altitude_m
    w, h = sc.map.width_m, sc.map.height_m
    lane = 40.0
    n0 = (sysid - 1) * h / 3
    items = [MissionItem(0, mav.MAV_CMD_NAV_WAYPOINT), MissionItem(1, mav.MAV_CMD_NAV_TAKEOFF, z=alt)]
    n, k = n0 + lane / 2, 0
    while n < n0 + h / 3:
        for e in ((20.0, w - 20.0) if k % 2 == 0 else (w - 20.0, 20.0)):
            lat, lon, _ = frame.to_latlon(e, n)
            items.append(MissionItem(len(items), mav.MAV_CMD_NAV_WAYPOINT, x=int(round(lat * 1e7)),
                                     y=int(round(lon * 1e7)), z=alt))
        n += lane
        k += 1
    return items


def test_demo_team_sweeps_until_all_found():
    sc = load_scenario("demo")
    port = free_port()
    runner = SitlRunner(sc, RunnerConfig(speedup=0.0, out_addrs=(("127.0.0.1", port),), base_port=0, zenoh=False))
    cl = Client(port)
    try:
        with SitlThread(runner):
            types = {}
            t_end = time.monotonic() + 20
            while len(types) < 5 and time.monotonic() < t_end:
                m = cl.recv("HEARTBEAT", 1.0)
                if m is not None:
                    types[m.get_srcSystem()] = m.type
            assert types == {1: 2, 2: 2, 3: 2, 4: 1, 5: 1}  # 3 quadrotors, then 2 fixed-wings
            for sysid in (1, 2, 3):
                assert cl.upload_mission(sysid, _sweep(runner.frame, sysid, sc)) == mav.MAV_MISSION_ACCEPTED
                assert cl.set_mode(sysid, CopterMode.GUIDED).result == mav.MAV_RESULT_ACCEPTED
                assert cl.command(sysid, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
                assert cl.set_mode(sysid, CopterMode.AUTO).result == mav.MAV_RESULT_ACCEPTED
            t_end = time.monotonic() + 400
            while runner.referee.time_to_find_all_s is None and time.monotonic() < t_end:
                cl.recv("FIRE_DETECTION", 1.0)
    finally:
        cl.close()
    assert runner.referee.time_to_find_all_s is not None, runner.summary()
    assert runner.camera.n_detections > 0
    assert all(ep.stats.rx_malformed == 0 for ep in runner.endpoints)
    assert not any(getattr(v, "crashed", False) for v in runner.vehicles)
