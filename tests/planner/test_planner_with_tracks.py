"""The planner on real EKF tracks (estimators.FirespotTracker fed with simulated detections)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from models.world import FireWorld
from planner import PlannerConfig, PlannerTarget, TankerState, allocate, build_waypoint_list

estimators = pytest.importorskip("estimators")


def _tracks():
    sc = load_scenario("paper")
    world = FireWorld(sc, seed=2)
    tracker = estimators.FirespotTracker(sc)
    noise = estimators.MeasurementNoise.from_scenario(sc)
    rng = np.random.default_rng(0)
    ids, _ = world.positions()
    for k in range(5):
        t = 2.0 * k
        world.advance_to(t)
        spots = [world.spot(int(i)) for i in ids[:8]]
        tracker.update(t, [estimators.simulate_detection(s, (s.x_m + 5.0, s.y_m, 60.0), rng, noise, t_s=t)
                           for s in spots])
    return sc, world, tracker


def test_tracks_satisfy_the_protocol_and_get_a_plan():
    sc, world, tracker = _tracks()
    tracks = tracker.confirmed_tracks()
    assert len(tracks) >= 4 and all(isinstance(t, PlannerTarget) for t in tracks)
    tk = TankerState.from_scenario(sc, 7, (sc.site.airbase_e_m, sc.site.airbase_n_m), math.pi / 4)
    for case in (1, 2, 3):
        plan = build_waypoint_list(tracks, tk, now_s=tracker.t_s, config=PlannerConfig.from_scenario(sc, case=case))
        assert plan.n_points >= 1 and plan.t_ub_s > 0
        json.dumps(plan.to_dict(), allow_nan=False)
        # Each drop point is near the true fires it serves (tracks are a few metres off).
        truth = {s.id: np.array([s.x_m, s.y_m]) for s in (world.spot(int(i)) for i in world.positions()[0])}
        near = [min(math.hypot(p.e_m - q[0], p.n_m - q[1]) for q in truth.values()) for p in plan.points]
        assert max(near) < sc.mission.steiner_delta_m + 10.0
    alloc = allocate(tracks, [tk], PlannerConfig.from_scenario(sc), now_s=tracker.t_s, first_id=tracks[2].id)
    assert alloc.tanker_id == 7 and alloc.plan.points[0].track_ids[0] == tracks[2].id
