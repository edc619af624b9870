"""Planner cost: ``build_waypoint_list`` for 10 / 30 / 100 tracks (the decision loop's exploit)."""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from contracts.scenario import load_scenario
from models.world import FireWorld
from planner import LinearGaussianTarget, PlannerConfig, TankerState, build_waypoint_list, service_time_bound

__all__ = ["run"]


def _tracks(n: int, seed: int):
    """Tracks as the EKF would hand them over: the paper world's fires plus estimation noise."""
    sc = load_scenario("paper").replace(**{"fire.n_initial": n, "fire.n_clusters": min(n, max(6, n // 5))})
    world = FireWorld(sc, seed=seed)
    ids, xy = world.positions()
    rng = np.random.default_rng(seed)
    out = []
    for i, p in zip(ids, xy):
        s = world.spot(int(i))
        out.append(LinearGaussianTarget(int(i), p + rng.normal(0, 2, 2), np.array([s.vx_m_s, s.vy_m_s]) +
                                        rng.normal(0, 0.01, 2), np.eye(2) * 4.0, np.eye(2) * 1e-4, 0.01))
    return sc, out


def _median_call(fn, reps: int) -> float:
    fn()  # warm caches (imports, numpy dispatch)
    samples = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def run(quick: bool = False) -> str:
    reps = 20 if quick else 200
    rows, base = [], None
    for n in (10, 30, 100):
        sc, tracks = _tracks(n, seed=1)
        tk = TankerState.from_scenario(sc, 1, (sc.site.airbase_e_m, sc.site.airbase_n_m), math.pi / 4)
        cells = []
        for case in (3, 2, 1):
            cfg = PlannerConfig.from_scenario(sc, case=case)
            firsts = [t.id for t in tracks[:: max(1, n // 10)]]
            k = iter(range(10**9))

            def call(cfg=cfg, firsts=firsts, k=k, tracks=tracks, tk=tk):
                return build_waypoint_list(tracks, tk, config=cfg, first_id=firsts[next(k) % len(firsts)])

            cells.append(_median_call(call, reps))
            if case == 3:
                plan = call()
        base = base or cells[0]
        rows.append(f"| {n} | {cells[0] * 1e3:.3f} | {cells[0] / base:.2f}x | {cells[1] * 1e3:.3f} | "
                    f"{cells[2] * 1e3:.3f} | {plan.n_points} ({plan.cut_reason}) |")
    centres = np.array([[100.0, 200.0], [400.0, 300.0], [700.0, 650.0], [300.0, 900.0]])
    stb = _median_call(lambda: service_time_bound((-600.0, -600.0), centres, [0.1] * 4, 65.0, case=3,
                                                  fov_width_m=84.0), reps)
    return "\n".join([
        "## Planner (`planner.build_waypoint_list`)",
        "",
        "`python -m benchmarks planner` — wall time of one waypoint list (Steiner zones, nearest",
        "insertion + 2-opt, Dubins legs, T_UB, TEB, escape, battery) for the paper scenario's",
        "fires (`FireWorld`, 1 km map) with a tanker at the airbase, cycling the handed-over fire.",
        f"Medians of {reps} calls; ratio against the 10-track row of the same run. Goal: <= 2 ms",
        "at 30 tracks (the decision loop plans on every exploit). Baseline in the same run:",
        f"`service_time_bound` of a 4-point list (Case 3) takes {stb * 1e6:.1f} us.",
        "",
        "| tracks | Case 3 (default), ms | ratio vs 10 | Case 2, ms | Case 1, ms | Case 3 points (cut) |",
        "|---:|---:|---:|---:|---:|---|",
        *rows,
    ])
