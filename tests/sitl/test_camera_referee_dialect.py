"""Camera statistics (Monte Carlo against the scenario's numbers), the referee's score logic and
its Zenoh channel, and the dialect's reproducible generation."""

from __future__ import annotations

import json
import math
import socket
import time

import numpy as np
import pytest
from mavclient import free_port
from scipy import stats

from contracts.dialect import FIRE_DETECTION_ID, mavlink
from contracts.scenario import load_scenario
from models.camera import footprint_radius_m
from models.world import DropFootprint, FireWorld, SpotTruth, WorldSnapshot
from sitl.camera import Camera, CameraFrame
from sitl.referee import Referee, truth_fires_payload
from sitl.referee import open_referee_bus as ZenohBus


def _spot(i, x, y):
    return SpotTruth(i, x, y, 0.0, 0.0, 800.0, 800.0, 6.0, 5.0, 0.7, 0.0, -1, 0)


def _snap(spots):
    return WorldSnapshot(0.0, tuple(spots), len(spots), 0, ())


def test_footprint_edge_is_the_half_angle():
    h, alpha = 40.0, 35.0
    r = footprint_radius_m(h, alpha)
    assert math.degrees(math.atan2(r, h)) == pytest.approx(alpha)  # independent: the edge ray's angle
    sc = load_scenario("test")
    cam = Camera(sc, np.random.default_rng(0))
    inside, outside = _spot(0, 100.0 + 0.99 * r, 50.0), _spot(1, 100.0, 50.0 + 1.01 * r)
    seen = set()
    for _ in range(50):
        seen.update(cam.frame(0.0, 1, (100.0, 50.0, h), 0.5, _snap([inside, outside])).seen_ids)
    assert seen == {0}
    assert cam.frame(0.0, 1, (100.0, 50.0, 0.3), 0.5, _snap([inside])).detections == ()  # on the ground


def test_detection_probability_and_noise_match_the_scenario():
    sc = load_scenario("test").replace(**{"scouts.detection_probability": 0.7, "scouts.angle_noise_rad": 0.02})
    cam = Camera(sc, np.random.default_rng(42))
    h, p = 40.0, np.array([5.0, 2.0])
    spot = _spot(3, 17.0, -5.0)
    n_frames = 4000
    phi_err, r_err = [], []
    for k in range(n_frames):
        for d in cam.frame(k * 0.5, 1, (p[0], p[1], h), 0.5, _snap([spot])).detections:
            phi_err.append(d.phi_x_rad - math.atan2(spot.x_m - p[0], h))
            r_err.append(d.r_meas - spot.r)
    # detection rate: binomial test at 99.9 %
    assert stats.binomtest(len(phi_err), n_frames, 0.7).pvalue > 1e-3
    # noise: the sample variance within a chi-square 99.9 % interval of the configured std; unbiased
    for err, std in ((phi_err, 0.02), (r_err, sc.scouts.r_noise)):
        n = len(err)
        lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], n - 1) / (n - 1)
        assert lo * std**2 < np.var(err, ddof=1) < hi * std**2
        assert abs(np.mean(err)) < 4 * std / math.sqrt(n)


def test_clutter_is_poisson_at_the_scenario_rate_inside_the_footprint():
    sc = load_scenario("test").replace(**{"scouts.clutter_rate_per_s": 0.4})
    cam = Camera(sc, np.random.default_rng(7))
    h, dt, n_frames = 40.0, 0.5, 4000
    counts, offsets = [], []
    for k in range(n_frames):
        dets = cam.frame(k * dt, 1, (0.0, 0.0, h), dt, _snap([])).detections
        counts.append(len(dets))
        offsets += [math.hypot(*d.ground_enu) for d in dets]
    lam = 0.4 * dt
    assert abs(np.mean(counts) - lam) < 4 * math.sqrt(lam / n_frames)
    assert np.var(counts) == pytest.approx(lam, rel=0.15)  # Poisson: variance = mean
    assert max(offsets) <= footprint_radius_m(h, sc.scouts.camera_half_angle_deg) * (1 + 1e-9)


def test_referee_all_found_all_out_and_truth_payload():
    sc = load_scenario("test")
    world = FireWorld(sc)
    ref = Referee(world, bus=None)
    ids, xy = world.positions()
    ref.update(0.0)
    assert [e["kind"] for e in ref.events_published] == ["ignite", "ignite"]
    frame0 = CameraFrame(1.0, 1, xy[0][0], xy[0][1], 20.0, (int(ids[0]),), ())
    ref.observe_frames([frame0])
    ref.update(1.0)
    assert ref.time_to_find_all_s is None  # one of two seen
    ref.observe_frames([CameraFrame(2.0, 1, xy[1][0], xy[1][1], 20.0, (int(ids[1]),), ())])
    ref.update(2.0)
    assert ref.time_to_find_all_s == 2.0
    # drop enough retardant on both spots that they go out
    for _ in range(8):
        for e, n in xy:
            world.apply_drop(DropFootprint(e, n, 0.0, 30.0, 30.0))
    world.advance_to(3.0)
    ref.update(3.0)
    kinds = [e["kind"] for e in ref.events_published]
    assert kinds.count("all_found") == 1 and kinds[-1] == "all_out" and "drop" in kinds and "out" in kinds
    assert ref.time_to_extinguish_all_s == 3.0
    payload = truth_fires_payload(world)
    json.dumps(payload, allow_nan=False)
    assert payload["n_alive"] == 0 and payload["n_out"] == 2


def test_zenoh_bus_without_listener_does_not_hang_and_counts_bad_payloads():
    dead = free_port(socket.SOCK_STREAM)
    t0 = time.monotonic()
    bus = ZenohBus([f"tcp/127.0.0.1:{dead}"])
    try:
        assert time.monotonic() - t0 < 5.0
        bus.publish("firefight/truth/events", {"t": 0.0, "kind": "ignite"})
        bus.publish("firefight/truth/events", {"t": float("nan")})  # would be invalid JSON: refused, counted
        assert bus.n_published == 1 and bus.n_errors == 1
    finally:
        bus.close()


def test_zenoh_listener_started_after_the_sitl_still_gets_truth():
    import zenoh

    port = free_port(socket.SOCK_STREAM)
    bus = ZenohBus([f"tcp/127.0.0.1:{port}"])  # connects to a ground station that is not up yet
    got = []
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    try:
        time.sleep(0.5)
        gs = zenoh.open(conf)
        gs.declare_subscriber("firefight/truth/**", lambda s: got.append(s.payload.to_string()))
        t_end = time.monotonic() + 10
        while not got and time.monotonic() < t_end:
            bus.publish("firefight/truth/fires", {"t": 1.0, "n_alive": 0, "fires": []})
            time.sleep(0.1)
        gs.close()
    finally:
        bus.close()
    assert got and json.loads(got[0])["t"] == 1.0


def test_dialect_regenerates_byte_for_byte():
    from contracts.dialect.regenerate import GENERATED_PATH, generate

    assert generate() == GENERATED_PATH.read_bytes()


def test_fire_detection_roundtrip_and_id_is_free_in_ardupilotmega():
    from pymavlink.dialects.v20 import ardupilotmega

    assert FIRE_DETECTION_ID not in ardupilotmega.mavlink_map
    assert mavlink.mavlink_map[FIRE_DETECTION_ID].name == "FIRE_DETECTION"
    m = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    fields = dict(time_usec=123_456_789, detection_seq=7, scout_sysid=3, scout_e_m=10.5, scout_n_m=-3.25,
                  scout_u_m=40.0, scout_lat=-353632620, scout_lon=1491652370, phi_x_rad=0.125, phi_y_rad=-0.5,
                  r_meas=6.5, u_meas=4.75, theta_meas_rad=0.75, intensity_kw_m=812.5, angle_std_rad=0.0078125,
                  r_std=0.5, u_std=0.5, theta_std_rad=0.125)
    buf = mavlink.MAVLink_fire_detection_message(**fields).pack(m)
    back = mavlink.MAVLink(None).decode(bytearray(buf))
    assert back.get_srcSystem() == 3 and {k: getattr(back, k) for k in fields} == fields  # values exact in float32
    assert buf[0] == mavlink.PROTOCOL_MARKER_V2
    # a plain ardupilotmega parser (e.g. MAVProxy's) does not choke on it: an unknown message, no crash
    other = ardupilotmega.MAVLink(None)
    other.robust_parsing = True
    assert other.parse_char(buf).get_type() == f"UNKNOWN_{FIRE_DETECTION_ID}"

