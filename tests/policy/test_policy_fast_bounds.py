"""The compiled per-candidate T_UB feature against the readable one (issue 14, prediction speed).

``policy.durations.planner_service_bounds_fast`` (one numba loop over all (tanker, fire) pairs)
must give the same float64 numbers, bit for bit, as ``planner_service_bounds`` (numpy over the
candidates, per tanker, built on ``first_point_bounds``; that one is held equal to the planner in
tests/policy/test_policy_planner_bound.py): over random tanker states and fires (every branch:
no load, battery cuts, the return-home leg, the heading search near the tanker, fires faster
than the tanker) and over every decision of real `paper` episodes.
"""

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from policy.baselines import EpsilonGreedy
from policy.discrete_event import FirefightCore
from policy.durations import (
    TeamModel,
    _service_bounds_kernel,
    planner_constants,
    planner_service_bounds,
    planner_service_bounds_fast,
    tanker_rows,
)
from policy.encoding import TankerInfo


def _random_tankers(rng, k):
    out = []
    for _ in range(k):
        far = rng.choice([rng.uniform(0.0, 900.0), rng.uniform(0.0, 6000.0)])  # close: the run-in search
        ang = rng.uniform(0, 2 * math.pi)
        out.append(TankerInfo(500.0 + far * math.sin(ang), 500.0 + far * math.cos(ang),
                              float(rng.choice([0.0, rng.uniform(0.0, 600.0)])), int(rng.integers(0, 4)),
                              float(rng.uniform(0, 2 * math.pi)),
                              float(rng.choice([math.inf, rng.uniform(30.0, 3600.0)]))))
    return tuple(out)


@pytest.mark.parametrize("name", ["paper", "paper_v1", "demo", "test"])
def test_compiled_feature_is_bit_equal_over_random_tankers_and_fires(name):
    team = TeamModel.from_scenario(load_scenario(name))
    rng = np.random.default_rng(140)
    pc = planner_constants(team)
    seen = {"finite": 0, "inf": 0, "searched": 0}
    for _ in range(150):
        tankers = _random_tankers(rng, int(rng.integers(1, 4)))
        k = int(rng.integers(0, 40))
        e, n = rng.uniform(-200.0, 1200.0, k), rng.uniform(-200.0, 1200.0, k)
        speed = rng.choice([0.0, 0.05, 0.5, 30.0], k) * rng.uniform(0.0, 1.0, k)  # 30 m/s: faster than a tanker
        std = rng.choice([0.0, 0.01, 0.1, 2.0], k) * rng.uniform(0.0, 1.0, k)
        ready = rng.uniform(0.0, 900.0, k)
        want = planner_service_bounds(tankers, e, n, speed, std, ready, team)
        got = planner_service_bounds_fast(tankers, e, n, speed, std, ready, team, pc)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert np.array_equal(got, want), (got, want)
        seen["finite"] += int(np.isfinite(want).sum())
        seen["inf"] += int(np.isinf(want).sum())
        seen["searched"] += int(_service_bounds_kernel(e, n, speed, std, ready, tanker_rows(tankers), pc)[1].sum())
    assert seen["finite"] > 200 and seen["inf"] > 50, seen
    if team.planner.run_in_m > 0:
        assert seen["searched"] > 5, seen  # the plain-Python heading search was exercised


def test_compiled_feature_is_bit_equal_on_every_decision_of_paper_episodes():
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    team = core.team
    rng, pol, n = np.random.default_rng(5), EpsilonGreedy(0.5), 0
    for seed in (101, 102):
        core.reset(seed)
        while not core.done and n < 700:
            inp = core.observation_input()
            fs = inp.fires
            if fs:
                pe, pn = inp.scouts_e_n[inp.agent_index]
                e, nn = np.array([f.e_m for f in fs]), np.array([f.n_m for f in fs])
                ready = inp.t_s + np.hypot(e - pe, nn - pn) / team.scout_speed_m_s + team.observe_time_s
                args = (inp.tankers, e, nn, np.array([f.speed_m_s for f in fs]),
                        np.array([f.speed_std_m_s for f in fs]), ready, team)
                assert np.array_equal(planner_service_bounds_fast(*args), planner_service_bounds(*args))
            core.step(pol.act(inp, rng))
            n += 1
    assert n > 300
