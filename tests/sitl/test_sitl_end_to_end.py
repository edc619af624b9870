"""The whole SITL with the real JSBSim vehicles: a pymavlink ground station flies a scout over the
fires and a tanker through a drop; detections arrive as FIRE_DETECTION, truth on Zenoh only.

The test may use ground truth (a FireWorld with the same seed) to check what the camera reported:
the code under test (camera, runner, endpoint) never hands truth to the client.
"""

from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
import pytest
import zenoh
from mavclient import Client, SitlThread, free_port

from contracts.dialect import mavlink as mav
from contracts.scenario import load_scenario
from contracts.vehicle import DROP_SERVO_CHANNEL, DROP_SERVO_PWM_RELEASE, CopterMode, MissionItem, PlaneMode
from models.aircraft import release_point
from models.camera import Detection
from models.world import FireWorld
from sitl.runner import RunnerConfig, SitlRunner

pytestmark = pytest.mark.timeout(240)


def _zenoh_listener(port: int, got: list):
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    sub = session.declare_subscriber("firefight/**",
                                     lambda s: got.append((str(s.key_expr), s.payload.to_string())))
    return session, sub


def _wp(frame, seq, e, n, alt, cmd=mav.MAV_CMD_NAV_WAYPOINT):
    lat, lon, _ = frame.to_latlon(e, n)
    return MissionItem(seq, cmd, x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=alt)


def _detection(m) -> Detection:
    return Detection(m.time_usec / 1e6, m.scout_sysid, m.scout_e_m, m.scout_n_m, m.scout_u_m, m.phi_x_rad,
                     m.phi_y_rad, m.r_meas, m.u_meas, m.theta_meas_rad, m.intensity_kw_m, m.angle_std_rad,
                     m.r_std, m.u_std, m.theta_std_rad)


def test_scout_finds_fires_tanker_drops_truth_only_on_zenoh():
    sc = load_scenario("test")
    truth = FireWorld(sc)  # same seed as the runner's world: the test's own copy of the truth
    ids, xy = truth.positions()
    frame_port, z_port = free_port(), free_port(socket.SOCK_STREAM)
    got: list = []
    session, _sub = _zenoh_listener(z_port, got)
    cfg = RunnerConfig(speedup=0.0, out_addrs=(("127.0.0.1", frame_port),), base_port=0,
                       zenoh_connect=(f"tcp/127.0.0.1:{z_port}",))
    runner = SitlRunner(sc, cfg)
    cl = Client(frame_port)
    scout_id, tanker_id = 1, 2
    try:
        with SitlThread(runner):
            fr = runner.frame
            assert cl.wait_heartbeat(scout_id, 20) and cl.wait_heartbeat(tanker_id, 20)
            alt = sc.scouts.altitude_m
            centre = xy.mean(axis=0)
            scout_items = [MissionItem(0, mav.MAV_CMD_NAV_WAYPOINT), MissionItem(1, mav.MAV_CMD_NAV_TAKEOFF, z=alt)]
            for k, (e, n) in enumerate(xy):
                scout_items.append(_wp(fr, 2 + k, e, n, alt))
            assert cl.upload_mission(scout_id, scout_items) == mav.MAV_MISSION_ACCEPTED
            assert cl.set_mode(scout_id, CopterMode.GUIDED).result == mav.MAV_RESULT_ACCEPTED
            assert cl.command(scout_id, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mav.MAV_RESULT_ACCEPTED
            assert cl.set_mode(scout_id, CopterMode.AUTO).result == mav.MAV_RESULT_ACCEPTED
            # the tanker (airborne) lines up on an eastbound run over the fire cluster and releases one
            # load where the retardant's throw puts the line on the cluster's centre
            h_t = sc.tankers.altitude_m
            rel = release_point(centre[0], centre[1], math.pi / 2, sc.tankers.cruise_speed_m_s, h_t)
            tanker_items = [MissionItem(0, mav.MAV_CMD_NAV_WAYPOINT),
                            _wp(fr, 1, *(centre - np.array([2500.0, 0.0])), h_t),
                            _wp(fr, 2, *(centre - np.array([1200.0, 0.0])), h_t),
                            _wp(fr, 3, *rel, h_t),
                            MissionItem(4, mav.MAV_CMD_DO_SET_SERVO, param1=DROP_SERVO_CHANNEL,
                                        param2=DROP_SERVO_PWM_RELEASE),
                            _wp(fr, 5, *(centre + np.array([600.0, 0.0])), h_t)]
            assert cl.upload_mission(tanker_id, tanker_items) == mav.MAV_MISSION_ACCEPTED
            assert cl.set_mode(tanker_id, PlaneMode.AUTO).result == mav.MAV_RESULT_ACCEPTED
            dets, reached = [], set()
            t_end = time.monotonic() + 120
            while time.monotonic() < t_end and (len(dets) < 20 or runner.drops_applied < 1):
                m = cl.recv(["FIRE_DETECTION", "MISSION_ITEM_REACHED"], 1.0)
                if m is None:
                    continue
                if m.get_type() == "FIRE_DETECTION":
                    dets.append((m.get_srcSystem(), _detection(m)))
                else:
                    reached.add((m.get_srcSystem(), m.seq))
            sim_t = runner.t_s
            t_end = time.monotonic() + 5.0  # let the referee's next tick and Zenoh deliver the drop's events

            def n_drop_events():
                return sum(1 for k, p in list(got) if k.endswith("events") and '"drop"' in p)

            while time.monotonic() < t_end and n_drop_events() < sum(e.kind == "drop" for e in runner.world.events):
                time.sleep(0.05)
    finally:
        cl.close()
        time.sleep(0.3)
        session.close()
    assert len(dets) >= 20, f"only {len(dets)} detections in {sim_t:.0f} sim s"
    assert runner.drops_applied >= 1, f"no drop by sim t={sim_t:.0f} s, reached {sorted(reached)}"
    sysid, drop = runner.drop_results[0]
    fp = drop.footprint
    # the line lands on the aim point (release point + throw, tanker physics and all) and hits a fire
    de, dn = fp.center_e_m - centre[0], fp.center_n_m - centre[1]
    along = de * math.sin(fp.heading_rad) + dn * math.cos(fp.heading_rad)
    across = de * math.cos(fp.heading_rad) - dn * math.sin(fp.heading_rad)
    assert sysid == tanker_id and abs(along) < 40.0 and abs(across) < 30.0, (along, across)
    assert drop.hit_ids, "the retardant line missed both fires"
    # every detection comes from the scout and points at a true fire within the noise
    radius = alt * math.tan(math.radians(sc.scouts.camera_half_angle_deg))
    for src, d in dets:
        assert src == scout_id == d.scout_sysid and d.problem() is None
        assert abs(d.scout_u_m - alt) < 8.0
        g = d.ground_enu
        # the fires move slowly (cm/s): the test's truth at t = 0 is a good reference
        err = np.min(np.hypot(*(xy - g).T))
        assert err < 3.0 + 0.05 * d.t_s, (err, d)  # angle noise 0.01 rad at 40 m, plus spread
        assert math.hypot(g[0] - d.scout_e_m, g[1] - d.scout_n_m) <= radius * 1.05
    keys = {k for k, _ in got}
    assert keys <= {"firefight/truth/fires", "firefight/truth/events"}  # the referee's channel only
    payloads = [(k, json.loads(p)) for k, p in got]  # strictly valid JSON (no NaN)
    fires = [p for k, p in payloads if k.endswith("fires")]
    events = [p for k, p in payloads if k.endswith("events")]
    out_ids = {e["spot_id"] for e in events if e["kind"] == "out"}
    last = {f["id"] for f in fires[-1]["fires"]}
    assert fires and fires[-1]["n_alive"] == len(last) and last <= set(ids) and last | out_ids == set(ids)
    assert any(e["kind"] == "all_found" for e in events)
    world_drop_events = [e for e in runner.world.events if e.kind == "drop"]
    assert len([e for e in events if e["kind"] == "drop"]) == len(world_drop_events)
    assert runner.referee.time_to_find_all_s is not None
    # truth never on MAVLink: only the dialect's FIRE_DETECTION carries fire information
    assert runner.endpoints[0].stats.rx_malformed == 0
