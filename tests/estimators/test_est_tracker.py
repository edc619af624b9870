"""Multi-target tracker: association, ids, clutter, re-association, merging, death, payload."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from estimators import Detection, FirespotTracker, MeasurementNoise, TrackerConfig, simulate_clutter, simulate_detection
from models.fire import spread_velocity
from models.world import SpotTruth

SC = load_scenario("test")
NOISE = MeasurementNoise.from_scenario(SC)


class Fire:
    """A truth fire moving by Eq. 1-2 with a chosen spread scale."""

    def __init__(self, q0, r=6.0, u=5.0, theta=0.0, scale=SC.fire.spread_scale_m_s, intensity=800.0):
        self.q0, self.r, self.u, self.th, self.i = np.array(q0, float), r, u, theta, intensity
        self.v = spread_velocity(r, u, theta, scale)

    def at(self, t):
        q = self.q0 + self.v * t
        return SpotTruth(0, q[0], q[1], self.v[0], self.v[1], self.i, self.i, self.r, self.u, self.th, 0.0, -1, 0)


def _run(tracker, fires, times, pose_fn, rng, sysid=1, clutter_per_s=0.0, poses=True, dt=1.0):
    radius = tracker.cfg.footprint_radius_m
    for t in times:
        p = pose_fn(t)
        dets = []
        for f in fires:
            s = f.at(t)
            if math.hypot(s.x_m - p[0], s.y_m - p[1]) <= radius(p[2]):
                dets.append(simulate_detection(s, p, rng, NOISE, t_s=t, scout_sysid=sysid))
        for _ in range(rng.poisson(clutter_per_s * dt)):
            dets.append(simulate_clutter(p, radius(p[2]), rng, NOISE, t_s=t, scout_sysid=sysid))
        tracker.update(t, dets, scout_poses={sysid: p} if poses else None)


def _nearest_track(tracker, q):
    return min(tracker.tracks, key=lambda tr: np.hypot(*(tr.position_m - q)))


@pytest.mark.parametrize("dtheta", [math.pi / 2, 0.5])
def test_crossing_fires_keep_their_ids(dtheta):
    scale = 0.2  # faster fires (0.58 m/s) so the paths cross within the test
    th_a, th_b = dtheta / 2, -dtheta / 2
    meet = np.array([150.0, 150.0])
    a, b = Fire(meet, theta=th_a, scale=scale), Fire(meet, theta=th_b, scale=scale)
    # start both 40 m before `meet` so that they are there at the same time
    t_meet = 40.0 / np.linalg.norm(a.v)
    a.q0, b.q0 = meet - a.v * t_meet, meet - b.v * t_meet
    tracker = FirespotTracker(SC.replace(**{"fire.spread_scale_m_s": scale}))
    rng = np.random.default_rng(4)
    _run(tracker, [a, b], np.arange(0.0, 20.0), lambda t: (150.0, 125.0 + 0.5 * t, 60.0), rng)
    ida = _nearest_track(tracker, np.array([a.at(19.0).x_m, a.at(19.0).y_m])).id
    idb = _nearest_track(tracker, np.array([b.at(19.0).x_m, b.at(19.0).y_m])).id
    assert ida != idb
    _run(tracker, [a, b], np.arange(20.0, 2 * t_meet), lambda t: (150.0, 125.0 + 0.5 * t, 60.0), rng)
    t_end = math.floor(2 * t_meet) - 1.0
    assert _nearest_track(tracker, np.array([a.at(t_end).x_m, a.at(t_end).y_m])).id == ida
    assert _nearest_track(tracker, np.array([b.at(t_end).x_m, b.at(t_end).y_m])).id == idb
    assert sorted(t.id for t in tracker.confirmed_tracks()) == sorted([ida, idb])
    assert tracker.counters["merges"] == 0


def test_nearby_parallel_fires_stay_two_tracks():
    a, b = Fire((150.0, 150.0), theta=0.7), Fire((154.0, 147.0), theta=0.7)  # 5 m apart, same R, U, theta
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(8)
    _run(tracker, [a, b], np.arange(0.0, 120.0, 2.0), lambda t: (152.0, 148.0, 40.0), rng)
    conf = tracker.confirmed_tracks()
    assert len(conf) == 2 and len(tracker.tracks) == 2
    ids = {_nearest_track(tracker, np.array([f.at(118.0).x_m, f.at(118.0).y_m])).id for f in (a, b)}
    assert ids == {1, 2}
    for tr in conf:
        assert tr.hits == 60


@pytest.mark.parametrize("use_poses", [True, False])
def test_clutter_creates_no_confirmed_track(use_poses):
    """Stated rate: 2 false detections per second per scout over a 28 m footprint, 300 s."""
    fire = Fire((150.0, 150.0), theta=1.0)
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(12)
    _run(tracker, [fire], np.arange(0.0, 300.0), lambda t: (152.0, 151.0, 40.0), rng, clutter_per_s=2.0,
         poses=use_poses)
    conf = tracker.confirmed_tracks()
    assert len(conf) == 1
    s = fire.at(299.0)
    assert np.hypot(*(conf[0].position_m - (s.x_m, s.y_m))) < 1.0
    assert conf[0].hits >= 299  # no clutter stole the fire's updates
    births = tracker.counters["births"]
    print(f"clutter births {births - 1}, live tentatives {len(tracker.tracks) - 1}, poses={use_poses}")
    assert births > 400
    if use_poses:  # seen-but-not-detected evidence kills clutter tracks quickly
        assert len(tracker.tracks) <= 5


def test_fire_seen_once_lost_then_seen_again_is_reassociated():
    fire = Fire((150.0, 150.0), theta=-2.0)
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(3)
    _run(tracker, [fire], [0.0], lambda t: (150.0, 150.0, 40.0), rng)
    (tr,) = tracker.tracks
    assert tr.hits == 1 and not tr.confirmed
    _run(tracker, [fire], np.arange(1.0, 240.0, 5.0), lambda t: (20.0, 20.0, 40.0), rng)  # scout elsewhere
    assert tracker.tracks == [tr]
    s = fire.at(240.0)
    _run(tracker, [fire], [240.0, 245.0], lambda t: (s.x_m + 3, s.y_m - 2, 40.0), rng)
    assert tracker.tracks == [tr] and tr.hits == 3 and tr.confirmed and tr.id == 1


def test_lost_confirmed_track_is_reassociated_after_ten_minutes():
    fire = Fire((150.0, 150.0), theta=2.5)
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(5)
    _run(tracker, [fire], np.arange(0.0, 10.0), lambda t: (151.0, 149.0, 40.0), rng)
    tracker.predict_to(610.0)
    s = fire.at(610.0)
    _run(tracker, [fire], [610.0], lambda t: (s.x_m, s.y_m, 40.0), rng)
    assert [t.id for t in tracker.tracks] == [1] and tracker.tracks[0].hits == 11


def test_report_no_detection_kills_after_k_misses():
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(1)
    near, far = Fire((100.0, 100.0)), Fire((250.0, 250.0))
    _run(tracker, [near, far], np.arange(0.0, 5.0), lambda t: (100.0, 100.0, 40.0), rng, poses=False)
    _run(tracker, [far], np.arange(5.0, 10.0), lambda t: (250.0, 250.0, 40.0), rng, poses=False)
    tn = _nearest_track(tracker, np.array([100.0, 100.0]))
    tf = _nearest_track(tracker, np.array([250.0, 250.0]))
    assert tn.confirmed and tf.confirmed
    assert tn.misses == 0 and tf.misses == 0  # the near fire was seen in every scan that looked at it
    lim = tracker.cfg.miss_limit_confirmed
    for k in range(lim - 1):
        assert tracker.report_no_detection(10.0 + k, (100.0, 100.0, 40.0)) == []
    assert tracker.report_no_detection(20.0, (100.0, 100.0, 40.0)) == [tn.id]
    assert tracker.tracks == [tf] and not tn.alive
    assert tracker.removed[-1][1:] == (tn.id, "missed")
    assert tracker.mark_out(tf.id) and tracker.tracks == []
    assert not tracker.mark_out(tf.id)


def test_duplicate_tracks_merge_but_distinct_nearby_fires_do_not():
    rng = np.random.default_rng(9)
    merged = 0
    trials = 300
    fire = Fire((150.0, 150.0))
    for _ in range(trials):
        tracker = FirespotTracker(SC)
        d1, d2 = (simulate_detection(fire.at(0.0), (150.0, 150.0, 40.0), rng, NOISE, t_s=0.0) for _ in range(2))
        ids = tracker.update(0.0, [d1, d2])
        merged += len(tracker.tracks) == 1
        if len(tracker.tracks) == 1:
            assert ids == [1, 1] and tracker.tracks[0].hits == 2
    frac = merged / trials
    print(f"duplicate births merged in {frac:.1%} (merge_probability {TrackerConfig().merge_probability})")
    assert abs(frac - TrackerConfig().merge_probability) < 0.05
    a, b = Fire((150.0, 150.0)), Fire((155.0, 150.0))
    for _ in range(100):
        tracker = FirespotTracker(SC)
        tracker.update(0.0, [simulate_detection(f.at(0.0), (152.0, 150.0, 40.0), rng, NOISE) for f in (a, b)])
        assert len(tracker.tracks) == 2


def test_two_scouts_seeing_one_fire_update_one_track():
    fire = Fire((150.0, 150.0))
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(2)
    for t in np.arange(0.0, 10.0):
        s = fire.at(t)
        dets = [simulate_detection(s, (140.0, 150.0, 40.0), rng, NOISE, t_s=t, scout_sysid=1),
                simulate_detection(s, (160.0, 145.0, 50.0), rng, NOISE, t_s=t, scout_sysid=2)]
        assert tracker.update(t, dets) == [1, 1]
    assert tracker.tracks[0].hits == 20


def test_uncertain_track_is_dropped():
    tracker = FirespotTracker(TrackerConfig.from_scenario(SC, max_position_std_m=3.0))
    rng = np.random.default_rng(0)
    tracker.update(0.0, [simulate_detection(Fire((10.0, 10.0)).at(0.0), (10.0, 10.0, 40.0), rng, NOISE)])
    tracker.update(200.0, [])
    assert len(tracker.tracks) == 1  # std ~ sqrt(0.01 * 200) = 1.4 m
    tracker.update(2000.0, [])
    assert tracker.tracks == [] and tracker.removed[-1][2] == "uncertain"


def test_malformed_and_stale_detections_are_dropped_and_counted():
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(0)
    good = simulate_detection(Fire((10.0, 10.0)).at(5.0), (10.0, 10.0, 40.0), rng, NOISE, t_s=5.0)
    bad = Detection(**{**good.__dict__, "scout_u_m": -3.0})
    nan = Detection(**{**good.__dict__, "r_meas": float("inf")})
    ids = tracker.update(5.0, [good, bad, nan, "junk"])
    assert ids == [1, None, None, None]
    stale = Detection(**{**good.__dict__, "t_s": 1.0})
    assert tracker.update(6.0, [stale]) == [None]
    late = Detection(**{**good.__dict__, "t_s": 5.5})  # half a second late: used at the tracker's time
    assert tracker.update(6.0, [late]) == [1] and tracker.tracks[0].hits == 2
    assert tracker.counters["dropped_invalid"] == 3 and tracker.counters["dropped_stale"] == 1
    assert tracker.counters["late"] == 1


def test_payload_shape_ids_and_intensity():
    tracker = FirespotTracker(SC)
    rng = np.random.default_rng(6)
    f1, f2 = Fire((100.0, 100.0), intensity=800.0), Fire((200.0, 200.0), intensity=300.0)
    _run(tracker, [f1], np.arange(0.0, 40.0), lambda t: (100.0, 100.0, 40.0), rng)
    _run(tracker, [f2], np.arange(40.0, 80.0), lambda t: (200.0, 200.0, 40.0), rng)
    tracker.mark_out(1)
    _run(tracker, [f1], np.arange(80.0, 83.0), lambda t: (100.0, 100.0, 40.0), rng)
    assert [t.id for t in tracker.tracks] == [2, 3]  # ids are never reused
    payload = tracker.tracks_payload()
    json.dumps(payload, allow_nan=False)
    entry = payload["tracks"][0]
    assert set(entry) == {"id", "e_m", "n_m", "ve_m_s", "vn_m_s", "cov_en_m2", "r", "u", "theta_rad",
                          "intensity_kw_m", "confirmed", "hits", "last_seen_t"}
    assert len(entry["cov_en_m2"]) == 4 and entry["confirmed"] is True and entry["hits"] == 40
    assert abs(entry["intensity_kw_m"] / 300.0 - 1.0) < 0.1
    tr = tracker.track(2)
    np.testing.assert_allclose(tr.velocity_m_s, [entry["ve_m_s"], entry["vn_m_s"]])
    np.testing.assert_allclose(tr.position_at(0.0), tr.position_m)
    assert tr.t_s == tracker.t_s == 82.0


def test_end_to_end_sweep_over_the_world_model():
    """A scout sweeps the test map (lawnmower at 40 m, 10 m/s, 1 frame/s, Pd 0.95, 0.5 clutter/s): every
    world fire ends up as one confirmed track whose 99.9% ellipse holds the truth; no others."""
    from estimators import simulate_scan
    from models.world import FireWorld

    sc = load_scenario("test")
    world = FireWorld(sc, seed=2)
    tracker = FirespotTracker(sc)
    rng = np.random.default_rng(0)
    radius = tracker.cfg.footprint_radius_m(40.0)
    t = 0.0
    for lane in range(int(sc.map.height_m // 40) + 1):  # east-west lanes 40 m apart (footprint 28 m)
        xs = np.arange(0.0, sc.map.width_m + 1, 10.0)
        for x in xs if lane % 2 == 0 else xs[::-1]:
            world.advance_to(t)
            pose = (float(x), 20.0 + 40.0 * lane, 40.0)
            spots = [world.spot(i) for i in world.alive_ids()]
            dets = simulate_scan(spots, pose, rng, NOISE, radius, t_s=t, scout_sysid=1,
                                 detection_probability=0.95, clutter_rate_per_s=0.5, dt_s=1.0)
            tracker.update(t, dets, scout_poses={1: pose})
            t += 1.0
    truth = world.snapshot().spots
    conf = tracker.confirmed_tracks()
    assert len(conf) == len(truth) > 0
    for s in truth:
        tr = _nearest_track(tracker, np.array([s.x_m, s.y_m]))
        e = tr.position_m - (s.x_m, s.y_m)
        assert tr.confirmed and e @ np.linalg.solve(tr.position_cov_at(0.0), e) < 13.8  # chi2(0.999, 2)
