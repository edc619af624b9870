"""T_UB of the duration model bounds the true intercept time (checked by brute-force pursuit)."""

import math

import numpy as np
import pytest

from contracts.scenario import load_scenario
from planner.bounds import case2_bounds
from policy.durations import TeamModel, case2_one_point_bounds, service_time_bound, service_time_bounds
from policy.encoding import TankerInfo

TEAM = TeamModel.from_scenario(load_scenario("paper"))


def _first_catch(d0, w, v, wait=0.0, dt=0.01, t_max=800.0):
    """Smallest t on a grid with |d0 + w t| <= v (t - wait): the pursuer waits, then flies straight."""
    t = np.arange(wait + dt, t_max, dt)
    gap = np.hypot(d0[0] + w[0] * t, d0[1] + w[1] * t) - v * (t - wait)
    return float(t[np.argmax(gap <= 0)])


def test_bound_covers_the_intercept_when_the_target_is_below_its_quantile_speed():
    rng = np.random.default_rng(5)
    for _ in range(200):
        wait = rng.choice([0.0, rng.uniform(0, 300)])
        tk = TankerInfo(*rng.uniform(-800, 800, 2), wait, 3)
        q = rng.uniform(0, 1000, 2)
        speed, std = rng.uniform(0.0, 0.5), rng.uniform(0.0, 0.2)
        zeta = speed + TEAM.z_alpha * std
        u = rng.uniform(0.0, zeta) * 20  # a true speed below the quantile, scaled up with zeta (below)
        ang = rng.uniform(0, 2 * math.pi)
        w = np.array([u * math.sin(ang), u * math.cos(ang)])
        bound = service_time_bound(tk, q[0], q[1], 20 * speed, 20 * std, 0.0, TEAM)
        caught = _first_catch(q - [tk.e_m, tk.n_m], w, TEAM.tanker_speed_m_s, wait)
        assert caught <= bound + 0.02


def test_scalar_bound_is_the_planners_case_2():
    tk = TankerInfo(100.0, -40.0, 75.0, 2)
    got = service_time_bound(tk, 500.0, 600.0, 0.3, 0.1, 20.0, TEAM)
    zeta = 0.3 + TEAM.z_alpha * 0.1
    wait, d = 55.0, math.hypot(400.0, 640.0)
    assert got == pytest.approx(wait + (d + zeta * wait) / (TEAM.tanker_speed_m_s - zeta), rel=1e-12)
    assert got == pytest.approx(float(case2_bounds([d], [0.0], [zeta], TEAM.tanker_speed_m_s, wait)[-1]))


def test_vectorised_case_2_equals_the_planners_bound_element_by_element():
    """The one vectorised copy of the planner's one-point Case 2: bit-equal, and inf where the planner has none."""
    rng = np.random.default_rng(8)
    v = TEAM.tanker_speed_m_s
    d = np.concatenate([rng.uniform(0, 5000, 300), [0.0, 0.0, 1e-9, 7e4]])
    wait = np.concatenate([rng.choice([0.0, 1.0], 300) * rng.uniform(0, 900, 300), [0.0, 12.0, 0.0, 3e4]])
    zeta = np.concatenate([rng.uniform(0, 1.2 * v, 300), [0.0, v, 0.5 * v, 0.999 * v]])  # some >= v: no bound
    got = case2_one_point_bounds(d, zeta, v, wait)
    n_none = 0
    for j in range(len(d)):
        want = case2_bounds([d[j]], [0.0], [zeta[j]], v, t0_s=wait[j])
        if want is None:
            n_none += 1
            assert got[j] == math.inf
        else:
            assert got[j] == float(want[-1])  # same operations in the same order
    assert 10 < n_none < len(d) - 10


def test_waiting_and_reloading_add_in_front():
    team = TEAM
    free = TankerInfo(0.0, 0.0, 0.0, 2)
    busy = TankerInfo(0.0, 0.0, 50.0, 2)
    empty = TankerInfo(0.0, 0.0, 0.0, 0)
    b0 = service_time_bound(free, 300.0, 400.0, 0.0, 0.0, 10.0, team)
    assert b0 == math.hypot(300, 400) / team.tanker_speed_m_s
    assert service_time_bound(busy, 300.0, 400.0, 0.0, 0.0, 10.0, team) == 40.0 + b0
    base = math.hypot(team.airbase_e_m, team.airbase_n_m) / team.tanker_speed_m_s + team.reload_time_s
    leg = math.hypot(300 - team.airbase_e_m, 400 - team.airbase_n_m) / team.tanker_speed_m_s
    assert abs(service_time_bound(empty, 300.0, 400.0, 0.0, 0.0, 10.0, team) - (base + leg)) < 1e-9


def test_vectorised_bounds_equal_the_scalar_minimum():
    rng = np.random.default_rng(2)
    tankers = [TankerInfo(100.0, -50.0, 30.0, 1), TankerInfo(-600.0, -600.0, 0.0, 0), TankerInfo(900, 900, 200, 4)]
    e, n = rng.uniform(0, 1000, 25), rng.uniform(0, 1000, 25)
    sp, sd, now = rng.uniform(0, 0.2, 25), rng.uniform(0, 0.1, 25), rng.uniform(0, 300, 25)
    got = service_time_bounds(tankers, e, n, sp, sd, now, TEAM)
    for j in range(25):
        want = min(service_time_bound(tk, e[j], n[j], sp[j], sd[j], now[j], TEAM) for tk in tankers)
        assert abs(got[j] - want) < 1e-9
