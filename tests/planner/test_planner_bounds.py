"""T_UB pieces against independent computations: time-stepped pursuit, numeric root finding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from planner import bounds


def _scan_intercept(d, u, v, t_max=2000.0, dt=1e-3):
    """Brute force: first grid time at which the target is within reach, |d + u t| <= v t."""
    t = np.arange(dt, t_max, dt)
    ok = np.hypot(d[0] + u[0] * t, d[1] + u[1] * t) <= v * t
    return float(t[np.argmax(ok)]) if ok.any() else None


def _pure_pursuit(d, u, v, dt=1e-3, t_max=2000.0):
    """Time-stepped pursuer that always flies straight at the target's current position."""
    p = np.zeros(2)
    q = np.array(d, dtype=float)
    t = 0.0
    while t < t_max:
        r = q - p
        dist = math.hypot(*r)
        if dist <= v * dt:
            return t + dist / v
        p = p + v * dt * r / dist
        q = q + np.asarray(u) * dt
        t += dt
    return None


@pytest.mark.parametrize("seed", range(6))
def test_intercept_equals_time_stepped_pursuit(seed):
    rng = np.random.default_rng(seed)
    d = rng.uniform(-300, 300, 2)
    u = rng.normal(0, 3, 2)
    v = float(rng.uniform(4, 12))
    tau = bounds.intercept_time(d, u, v)
    assert tau == pytest.approx(_scan_intercept(d, u, v), abs=2e-3)
    # Flying straight at the intercept point reaches the target exactly then.
    aim = d + u * tau
    assert math.hypot(*aim) == pytest.approx(v * tau, rel=1e-9)
    # Pure pursuit is slower than the intercept but within the conservative |d| / (v - |u|).
    pp = _pure_pursuit(d, u, v)
    assert tau - 1e-6 <= pp <= bounds.intercept_bound(math.hypot(*d), math.hypot(*u), v) + 2e-3


def test_intercept_of_a_faster_target_and_impossible_cases():
    # A faster target coming head-on is met; running away it is never caught.
    assert bounds.intercept_time((100.0, 0.0), (-20.0, 0.0), 5.0) == pytest.approx(100.0 / 25.0)
    assert _scan_intercept((100.0, 0.0), (-20.0, 0.0), 5.0) == pytest.approx(4.0, abs=2e-3)
    assert bounds.intercept_time((100.0, 0.0), (20.0, 0.0), 5.0) is None
    assert bounds.intercept_time((100.0, 0.0), (5.0, 0.0), 5.0) is None  # same speed, moving away
    assert bounds.intercept_time((100.0, 0.0), (-5.0, 0.0), 5.0) == pytest.approx(10.0)
    assert bounds.intercept_time((0.0, 0.0), (1.0, 0.0), 5.0) == 0.0
    assert bounds.intercept_bound(100.0, 5.0, 5.0) is None
    assert bounds.intercept_time((np.nan, 0.0), (0.0, 0.0), 5.0) is None


finite = st.one_of(st.floats(-1e4, 1e4), st.sampled_from([math.nan, math.inf, -math.inf, 0.0]))


@settings(max_examples=300, deadline=None)
@given(finite, finite, finite, finite, st.one_of(st.floats(-10, 100), st.just(math.nan)))
def test_bounds_never_nan_or_negative(dx, dy, ux, uy, v):
    for r in (bounds.intercept_time((dx, dy), (ux, uy), v), bounds.intercept_bound(abs(dx), abs(ux), v),
              bounds.spread_root(abs(dx), abs(ux) / 1e3, abs(uy) / 1e3),
              bounds.escape_time(abs(dx), 3, abs(ux) / 1e3, v, 50.0),
              bounds.service_time_bound((0, 0), [(dx, dy)], [abs(ux)], v, case=3)):
        assert r is None or (math.isfinite(r) and r >= 0)


@pytest.mark.parametrize("t2,a,b", [(50.0, 0.1, 0.004), (300.0, 0.3, 0.0005), (10.0, 0.9, 0.0002), (1.0, 0.0, 0.0)])
def test_case3_root_equals_numeric_solve(t2, a, b):
    z = bounds.spread_root(t2, a, b)
    f = lambda x: x - a * x * (b * x + 1.0) - t2
    hi = (1.0 - a) / (2.0 * a * b) if a * b > 0 else 1e9  # f rises to its maximum here
    assert z == pytest.approx(brentq(f, 0.0, hi, xtol=1e-12), rel=1e-9)
    assert z >= t2  # spreading never shortens the service


@pytest.mark.parametrize("t2,a,b", [(300.0, 0.5, 0.01), (10.0, 1.0, 0.001), (10.0, 1.5, 0.0)])
def test_case3_no_root_when_the_equation_has_none(t2, a, b):
    assert bounds.spread_root(t2, a, b) is None
    z = np.linspace(0.0, 1e5, 200_001)
    assert np.all(z - a * z * (b * z + 1.0) < t2)  # f never reaches T2: no finite bound


def test_case2_chain_and_case3_wrappers():
    chords, over, zetas = [100.0, 50.0], [0.0, 10.0], [0.5, 0.2]
    b = bounds.case2_bounds(chords, over, zetas, 10.0, t0_s=5.0)
    b0 = 5.0 + (100.0 + 0.5 * 5.0) / 9.5
    assert b[0] == pytest.approx(b0)
    s1 = b0 + 1.0
    assert b[1] == pytest.approx(s1 + (50.0 + 0.2 * s1 + 0.5 * b0) / 9.8)
    assert bounds.case2_bounds([10.0], [0.0], [11.0], 10.0) is None
    assert np.allclose(bounds.case1_bounds([100.0, 50.0], 10.0), [10.0, 15.0])
    t3 = bounds.case3_bound(b[1], 2, 0.5, 10.0, 30.0)
    assert t3 == pytest.approx(bounds.spread_root(b[1], 2 * 2 * 0.5 / 10.0, 2 * 0.5 / 30.0))
    # Escape: delta = dL / (v/2 - 2 zeta (n-1)); no root once that denominator is <= 0.
    assert bounds.escape_time(1000.0, 10, 0.3, 10.0, 50.0) is None
    e = bounds.escape_time(100.0, 2, 0.1, 10.0, 50.0)
    assert e == pytest.approx(bounds.spread_root(100.0 / (5.0 - 0.2), 0.04, 0.004))


def test_battery_clamp_guarantee_and_service_time_bound():
    # A battery that cannot cover the job gives "no bound", not the battery time (issue 13).
    assert bounds.clamp_to_battery(100.0, 60.0) is None
    assert bounds.clamp_to_battery(100.0, 0.0) is None
    assert bounds.clamp_to_battery(100.0, math.nan) is None
    assert bounds.clamp_to_battery(60.0, 100.0) == 60.0
    assert bounds.clamp_to_battery(60.0, 60.0) == 60.0
    assert bounds.clamp_to_battery(None, 60.0) is None
    assert bounds.guarantee_probability(0.05, 3) == pytest.approx(0.95**3)
    pts = [(100.0, 0.0), (100.0, 100.0)]
    assert bounds.service_time_bound((0, 0), pts, [0.0, 0.0], 10.0, case=1) == pytest.approx(20.0)
    t2 = bounds.service_time_bound((0, 0), pts, [0.5, 0.5], 10.0, case=2)
    t3 = bounds.service_time_bound((0, 0), pts, [0.5, 0.5], 10.0, case=3, fov_width_m=30.0)
    assert 20.0 < t2 < t3
    assert bounds.service_time_bound((0, 0), pts, [0.5, 0.5], 10.0, battery_s=15.0) is None
    assert bounds.service_time_bound((0, 0), pts, [0.5, 0.5], 10.0, battery_s=t2) == t2
    assert bounds.service_time_bound((0, 0), [], [], 10.0) == 0.0


@pytest.mark.parametrize("alpha", [0.0, 1.0, 1.5, -0.1, math.nan, math.inf, "0.05", None])
def test_guarantee_rejects_an_alpha_outside_the_open_unit_interval(alpha):
    with pytest.raises(ValueError, match="alpha"):
        bounds.guarantee_probability(alpha, 2)


@pytest.mark.parametrize("n", [0, -2, 2.5, math.nan, True, None])
def test_guarantee_rejects_n_below_one_or_not_an_integer(n):
    with pytest.raises(ValueError, match="n = "):
        bounds.guarantee_probability(0.05, n)


def test_guarantee_is_the_frequency_of_n_independent_events():
    rng = np.random.default_rng(4)
    for alpha, n in [(0.05, 1), (0.3, 3), (0.5, np.int64(4))]:
        hits = np.mean(np.all(rng.random((200_000, int(n))) >= alpha, axis=1))
        assert bounds.guarantee_probability(alpha, n) == pytest.approx(hits, abs=0.005)


@pytest.mark.parametrize("case", [0, 4, -1, 2.5, "2", None, True])
def test_service_time_bound_rejects_an_unknown_case(case):
    with pytest.raises(ValueError, match="case"):
        bounds.service_time_bound((0, 0), [(100.0, 0.0)], [0.1], 10.0, case=case)


@pytest.mark.parametrize("kwargs,name", [
    (dict(centres_m=[(100.0, 0.0), (0.0, 100.0)], zetas_m_s=[0.1]), "zetas_m_s"),
    (dict(centres_m=[(100.0, 0.0)], zetas_m_s=[0.1, 0.2]), "zetas_m_s"),
    (dict(centres_m=[(100.0, 0.0)], zetas_m_s=[0.1], overheads_m=[0.0, 1.0]), "overheads_m"),
    (dict(centres_m=[(100.0, 0.0, 5.0)], zetas_m_s=[0.1]), "centres_m"),
    (dict(centres_m=[(100.0, 0.0)], zetas_m_s=[0.1], start_m=(0.0, 0.0, 0.0)), "start_m"),
])
def test_service_time_bound_names_the_argument_of_mismatched_lengths(kwargs, name):
    kw = dict(start_m=(0.0, 0.0), speed_m_s=10.0) | kwargs
    with pytest.raises(ValueError, match=name):
        bounds.service_time_bound(**kw)


def test_chained_bounds_name_mismatched_lengths():
    with pytest.raises(ValueError, match="overheads_m has 1"):
        bounds.case2_bounds([10.0, 20.0], [0.0], [0.1, 0.1], 10.0)
    with pytest.raises(ValueError, match="velocities_m_s has 1"):
        bounds.expected_arrivals((0, 0), np.zeros((2, 2)), np.zeros((1, 2)), [0.0, 0.0], 10.0)
