"""World advance cost per simulated second for 10 / 100 / 1,000 live spots."""

from __future__ import annotations

import statistics
import time

from contracts.scenario import load_scenario
from models.world import DropFootprint, FireWorld

__all__ = ["run"]


def _scenario(n_spots: int):
    # spotting on, so the event queue does real work; enough fuel that nothing dies in the window
    return load_scenario("paper").replace(**{
        "fire.n_initial": n_spots, "fire.n_clusters": min(n_spots, 20), "fire.max_spots": 4 * n_spots,
        "fire.spotting_rate_per_s": 1e-3, "fire.decay_lambda": 0.0})


def _time_advance(n_spots: int, sim_s: float, step_s: float, reps: int) -> float:
    """Median wall seconds per simulated second, stepping at ``step_s`` like the SITL does."""
    samples = []
    for rep in range(reps):
        world = FireWorld(_scenario(n_spots), seed=rep)
        t, t0 = 0.0, time.perf_counter()
        while t < sim_s:
            t += step_s
            world.advance_to(t)
        samples.append((time.perf_counter() - t0) / sim_s)
    return statistics.median(samples)


def _time_queries(n_spots: int, reps: int) -> tuple[float, float]:
    world = FireWorld(_scenario(n_spots), seed=0)
    snap, drop = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        world.snapshot()
        snap.append(time.perf_counter() - t0)
        ids, xy = world.positions()
        t0 = time.perf_counter()
        world.apply_drop(DropFootprint(xy[0, 0], xy[0, 1], 0.0, 120.0, 40.0))
        drop.append(time.perf_counter() - t0)
    return statistics.median(snap), statistics.median(drop)


def run(quick: bool = False) -> str:
    reps = 3 if quick else 7
    sim_s = 60.0 if quick else 300.0
    rows = []
    base = None
    for n in (10, 100, 1000):
        per_s = _time_advance(n, sim_s, 0.5, reps)  # SITL: world at 2 Hz
        jump = _time_advance(n, sim_s, sim_s, reps)  # discrete-event env: one jump
        snap, drop = _time_queries(n, reps)
        base = base or per_s
        rows.append(f"| {n} | {per_s * 1e6:.1f} | {per_s / base:.1f}x | {jump * 1e6:.1f} | "
                    f"{snap * 1e3:.3f} | {drop * 1e3:.3f} |")
    return "\n".join([
        "## World model (`models.world.FireWorld`)",
        "",
        "`python -m benchmarks world` — wall time to advance the fire world, per simulated second,",
        "with spotting on (rate 1e-3 /s per spot). 'stepped' advances in 0.5 s steps (the SITL's",
        "2 Hz world rate); 'one jump' advances the whole window in one call (the discrete-event",
        "env). Ratio is against the 10-spot row of the same run. Medians of "
        f"{reps} runs of {sim_s:.0f} simulated s.",
        "",
        "| live spots | stepped, us per sim s | ratio vs 10 | one jump, us per sim s | snapshot, ms | drop, ms |",
        "|---:|---:|---:|---:|---:|---:|",
        *rows,
    ])
