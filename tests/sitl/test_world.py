"""The fire world's physics, checked against computations written out here independently."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from contracts.scenario import load_scenario
from models.world import DropFootprint, FireWorld


def _c_of(r: float, u: float) -> float:
    """FARSITE spread rate written out from the paper's text (not from models.fire)."""
    lb = 0.936 * math.exp(0.256 * u) + 0.461 * math.exp(-0.154 * u) - 0.397
    gb = lb * lb - 1.0
    return r * (1.0 - lb / (lb + math.sqrt(gb)))


def _quiet(sc, **fire):
    """A scenario whose fires neither spot nor change intensity unless asked to."""
    base = {"fire.spotting_rate_per_s": 0.0, "fire.growth_rate_per_s": 0.0, "fire.decay_lambda": 0.0}
    base.update({f"fire.{k}": v for k, v in fire.items()})
    return sc.replace(**base)


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def test_displacement_is_spread_rate_times_direction_times_time(paper):
    sc = _quiet(paper, prune_threshold_kw_m=0.0).replace(**{"map.cell_size_m": 1000.0})  # no spot reaches the edge
    world = FireWorld(sc, seed=3)
    start = {s.id: s for s in world.snapshot().spots}
    world.advance_to(900.0)
    for s in world.snapshot().spots:
        s0 = start[s.id]
        speed = sc.fire.spread_scale_m_s * _c_of(s0.r, s0.u)
        expect = np.array([s0.x_m, s0.y_m]) + speed * 900.0 * np.array([math.sin(s0.theta_rad), math.cos(s0.theta_rad)])
        assert np.allclose([s.x_m, s.y_m], expect, atol=1e-9, rtol=0)


def test_map_edge_is_a_fire_break(paper):
    sc = _quiet(paper, spread_scale_m_s=1.0, prune_threshold_kw_m=0.0)
    world = FireWorld(sc, seed=1)
    world.advance_to(1e5)
    xy = world.snapshot().positions
    assert len(xy) == sc.fire.n_initial
    assert (xy >= -1e-9).all()
    assert (xy[:, 0] <= sc.map.width_m + 1e-9).all() and (xy[:, 1] <= sc.map.height_m + 1e-9).all()
    # every spot ended on the boundary it ran into, and stands still there
    on_edge = (np.isclose(xy, 0.0, atol=1e-6) | np.isclose(xy, [sc.map.width_m, sc.map.height_m], atol=1e-6)).any(1)
    assert on_edge.all()
    assert all(s.vx_m_s == 0.0 and s.vy_m_s == 0.0 for s in world.snapshot().spots)


def test_decay_law_without_growth_is_exponential_in_t_over_r(paper):
    lam = 0.01
    sc = _quiet(paper, decay_lambda=lam, prune_threshold_kw_m=0.0)
    world = FireWorld(sc, seed=5)
    start = {s.id: s for s in world.snapshot().spots}
    world.advance_to(250.0)
    for s in world.snapshot().spots:
        s0 = start[s.id]
        assert s.intensity_kw_m == pytest.approx(s0.intensity_kw_m * math.exp(-lam * 250.0 / s0.r), rel=1e-10)


def test_growth_and_decay_match_a_numerical_ode_solution(paper):
    g, lam, imax = 3e-3, 4e-3, 3000.0
    sc = _quiet(paper, growth_rate_per_s=g, decay_lambda=lam, intensity_max_kw_m=imax, prune_threshold_kw_m=0.0)
    world = FireWorld(sc, seed=2)
    start = {s.id: s for s in world.snapshot().spots}
    world.advance_to(1200.0)
    for s in world.snapshot().spots[:8]:
        s0 = start[s.id]
        sol = solve_ivp(lambda t, i, r=s0.r: g * i * (1 - i / imax) - lam / r * i, (0, 1200.0),
                        [s0.intensity_kw_m], rtol=1e-11, atol=1e-9)
        assert s.intensity_kw_m == pytest.approx(sol.y[0, -1], rel=1e-6, abs=1e-6)


def test_natural_pruning_happens_exactly_when_intensity_crosses_the_threshold(paper):
    lam, thr = 0.05, 200.0
    sc = _quiet(paper, decay_lambda=lam, prune_threshold_kw_m=thr)
    world = FireWorld(sc, seed=4)
    start = {s.id: s for s in world.snapshot().spots}
    world.advance_to(5000.0)
    outs = {e.spot_id: e for e in world.events if e.kind == "out"}
    for sid, s0 in start.items():
        if s0.intensity_kw_m <= thr:
            continue
        t_expect = s0.r / lam * math.log(s0.intensity_kw_m / thr)
        if t_expect < 5000.0:
            assert outs[sid].t_s == pytest.approx(t_expect, rel=1e-9)
            assert outs[sid].detail == "decay"
        else:
            assert sid not in outs


def test_retardant_multiplies_intensity_inside_footprint_only(paper):
    sc = _quiet(paper, prune_threshold_kw_m=1.0)
    world = FireWorld(sc, seed=6)
    world.advance_to(10.0)
    before = {s.id: s for s in world.snapshot().spots}
    target = next(iter(before.values()))
    fp = DropFootprint(target.x_m, target.y_m, 0.3, 0.5, 0.5)  # tiny: hits only the target
    res = world.apply_drop(fp)
    assert res.hit_ids == (target.id,)
    c = res.coefficients[0]
    assert sc.fire.retardant_coefficient_min <= c <= sc.fire.retardant_coefficient_max
    after = {s.id: s for s in world.snapshot().spots}
    assert after[target.id].intensity_kw_m == pytest.approx(before[target.id].intensity_kw_m * c, rel=1e-12)
    for sid, s in after.items():
        if sid != target.id:
            assert s.intensity_kw_m == before[sid].intensity_kw_m
    # a drop far from every fire changes nothing
    miss = world.apply_drop(DropFootprint(-5000.0, -5000.0, 0.0, 100.0, 40.0))
    assert miss.hit_ids == ()
    assert {s.id: s.intensity_kw_m for s in world.snapshot().spots} == {s.id: s.intensity_kw_m for s in after.values()}


def test_footprint_is_an_oriented_rectangle():
    fp = DropFootprint(0.0, 0.0, math.pi / 2, 100.0, 20.0)  # track due east: long along x
    assert fp.contains([[49.0, 9.0]])[0] and not fp.contains([[51.0, 0.0]])[0] and not fp.contains([[0.0, 11.0]])[0]


def test_retardant_outcome_is_the_same_whenever_the_drop_happens(paper):
    """The coefficient is keyed by (seed, spot, drop number), not by time or call order."""
    sc = _quiet(paper, prune_threshold_kw_m=0.0)
    coefs = []
    for t in (5.0, 500.0):
        world = FireWorld(sc, seed=11)
        world.advance_to(t)
        s = world.snapshot().spots[0]
        coefs.append(world.apply_drop(DropFootprint(s.x_m, s.y_m, 0.0, 1.0, 1.0)).coefficients)
    assert coefs[0] == coefs[1]


def test_pruned_cells_stay_burnt_and_never_reignite(paper):
    """Two spots in one cell; put one out: every later spotting attempt into that cell is refused."""
    sc = paper.replace(**{"fire.n_initial": 2, "fire.n_clusters": 1, "fire.cluster_radius_m": 0.5,
                          "fire.spread_scale_m_s": 0.0, "fire.max_spots": 50,
                          "fire.spotting_rate_per_s": 0.02, "fire.spotting_distance_m": 0.2,
                          "fire.spotting_lateral_m": 0.0, "fire.spotting_intensity_fraction": 1.0,
                          "fire.growth_rate_per_s": 0.0, "fire.decay_lambda": 0.0,
                          "fire.prune_threshold_kw_m": 50.0, "fire.retardant_coefficient_max": 0.01,
                          "fire.retardant_coefficient_min": 0.01})
    world = FireWorld(sc, seed=1)
    a, b = world.snapshot().spots
    cell = world.cell_of((a.x_m, a.y_m))
    assert world.cell_of((b.x_m, b.y_m)) == cell, "precondition: both spots share a cell"
    res = world.apply_drop(DropFootprint(a.x_m, a.y_m, 0.0, 0.01, 0.01))
    assert res.extinguished_ids == (a.id,)
    assert world.burnt[cell[1], cell[0]]
    world.advance_to(1000.0)
    assert world.burnt[cell[1], cell[0]]
    assert world.n_spotting_blocked > 5  # the survivor kept throwing embers into the burnt cell ...
    assert world.n_born == 2  # ... and none of them ignited


def test_heat_radiation_sums_overlapping_spots_linearly(paper):
    sc = _quiet(paper)
    world = FireWorld(sc, seed=9)
    ids, q = world.positions()
    inten = world.intensities()
    pts = np.vstack([q[:5] + 3.0, np.random.default_rng(0).uniform(0, sc.map.width_m, (200, 2))])
    sig, rng_m = sc.fire.radiation_sigma_m, sc.fire.radiation_range_m
    expect = np.zeros(len(pts))
    for (x, y), i in zip(q, inten):  # one spot at a time, then added up
        d = np.hypot(pts[:, 0] - x, pts[:, 1] - y)
        expect += np.where(d <= rng_m, i * np.exp(-d**2 / (2 * sig**2)), 0.0)
    assert np.allclose(world.intensity_at(pts), expect, rtol=1e-12, atol=1e-9)
    grid = world.intensity_grid()
    cs = sc.map.cell_size_m
    centres = np.array([[(ix + 0.5) * cs, (iy + 0.5) * cs] for iy in range(sc.map.height_cells)
                        for ix in range(sc.map.width_cells)])
    assert np.allclose(grid.ravel(), world.intensity_at(centres), rtol=1e-12, atol=1e-9)


def _history(world):
    return [(round(e.t_s, 9), e.kind, e.spot_id, e.detail) for e in world.events]


def test_same_seed_same_history_and_different_seed_differs(paper):
    sc = paper.replace(**{"fire.spotting_rate_per_s": 2e-3})
    a, b, c = FireWorld(sc, seed=21), FireWorld(sc, seed=21), FireWorld(sc, seed=22)
    for w in (a, b, c):
        w.advance_to(1500.0)
    assert _history(a) == _history(b)
    assert _history(a) != _history(c)


def test_one_big_step_equals_many_small_steps(paper):
    sc = paper.replace(**{"fire.spotting_rate_per_s": 2e-3, "fire.decay_lambda": 0.02})
    one, many = FireWorld(sc, seed=8), FireWorld(sc, seed=8)
    one.advance_to(2000.0)
    rng = np.random.default_rng(1)
    t = 0.0
    while t < 2000.0:
        t = min(2000.0, t + rng.uniform(0.01, 30.0))
        many.advance_to(t)
    assert _history(one) == _history(many)
    a, b = one.snapshot(), many.snapshot()
    assert [s.id for s in a.spots] == [s.id for s in b.spots]
    assert np.allclose(a.positions, b.positions, atol=1e-9)  # stated tolerance: 1 nm
    assert len(a.spots) > sc.fire.n_initial // 2 and a.n_born > sc.fire.n_initial  # the test saw spotting


def test_spotting_is_a_poisson_process_at_its_rate(paper):
    """With no pruning and every child igniting, spots grow as a Yule process: E[N(T)] = N0 e^{rho T}."""
    rho, horizon = 1e-3, 600.0
    sc = _quiet(paper, spotting_rate_per_s=rho, spotting_intensity_fraction=1.0, prune_threshold_kw_m=0.0,
                spotting_distance_m=1.0, max_spots=1_000_000).replace(
        **{"map.width_cells": 10_000, "map.height_cells": 10_000, "fire.margin_m": 40_000.0})
    counts = []
    for seed in range(40):
        w = FireWorld(sc, seed=seed)
        w.advance_to(horizon)
        counts.append(w.n_born)
    n0 = sc.fire.n_initial
    mean, expect = np.mean(counts), n0 * math.exp(rho * horizon)
    # Var N(T) = N0 e^{rT}(e^{rT}-1) for a Yule process from N0 ancestors; 4 standard errors
    se = math.sqrt(n0 * math.exp(rho * horizon) * (math.exp(rho * horizon) - 1) / len(counts))
    assert abs(mean - expect) < 4 * se, (mean, expect, se)


def test_advancing_backwards_is_refused(paper):
    w = FireWorld(paper)
    w.advance_to(10.0)
    with pytest.raises(ValueError):
        w.advance_to(5.0)


def test_conformance_event_jumps_and_fixed_steps_agree_with_drops(paper):
    """The policy env jumps from event to event, the SITL steps at the world rate: with the same
    drops at the same times, both see the same fire history."""
    sc = paper.replace(**{"fire.spotting_rate_per_s": 1e-3})
    env_like, sitl_like = FireWorld(sc, seed=13), FireWorld(sc, seed=13)
    drops = [(137.25, 0), (400.0, 3), (400.0, 4), (951.5, 0)]  # (time, index among live spots)

    def drop(world, idx):
        ids, xy = world.positions()
        x, y = xy[idx % len(ids)]
        return world.apply_drop(DropFootprint(x, y, 0.7, 120.0, 40.0))

    res_env = []
    for t, idx in drops:  # env: one jump per event
        env_like.advance_to(t)
        res_env.append(drop(env_like, idx))
    env_like.advance_to(1500.0)
    res_sitl, t, k = [], 0.0, 0
    while t < 1500.0:  # SITL: fixed 0.5 s steps; drops land on the step where they happen
        t = round(t + 0.25, 6)
        while k < len(drops) and drops[k][0] <= t:
            sitl_like.advance_to(drops[k][0])
            res_sitl.append(drop(sitl_like, drops[k][1]))
            k += 1
        sitl_like.advance_to(t)
    assert [(r.hit_ids, r.coefficients) for r in res_env] == [(r.hit_ids, r.coefficients) for r in res_sitl]
    assert _history(env_like) == _history(sitl_like)
    assert np.allclose(env_like.snapshot().positions, sitl_like.snapshot().positions, atol=1e-9)
    assert sum(len(r.hit_ids) for r in res_env) >= 4
