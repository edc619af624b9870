"""How tight T_UB is: median T_UB / true service time, by fire speed over tanker speed.

T_UB is a bound (the coverage tests), so the ratio is >= 1 in most draws; how far above 1 it
is depends on how fast the fires are against the tanker: the bound closes every leg's drift
at the speed quantile zeta against ``v - zeta``. The true service time here is the Monte
Carlo truth of test_planner_coverage (velocities drawn from the posteriors, the tanker flying
the returned plan's overheads, then intercepting the true fire). Case 2, alpha = 0.05, random
plans of test_planner_flown with every fire at exactly the row's speed ratio (random
directions), velocity posteriors 10 % of that speed wide.

``PYTHONPATH=. python tests/planner/test_planner_tightness.py [plans per row]`` prints the
table quoted in docs/PLANNER.md.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from planner import build_waypoint_list

ROWS = (0.001, 0.01, 0.07, 0.15, 0.30, 0.45)


def tightness(kind: str, ratio: float, n_plans: int, seed: int = 0, run_in: bool = False) -> np.ndarray:
    """Per plan: T_UB / the median true service time (to the last point) over 500 draws."""
    from test_planner_coverage import _true_times
    from test_planner_flown import random_problem

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n_plans:
        targets, tk, cfg = random_problem(rng, kind, run_in, case=2, vel_std_frac=0.1, ratios=(ratio,),
                                          spread=(1.0, 1.0))
        cfg = dataclasses.replace(cfg, alpha=0.05)
        plan = build_waypoint_list(targets, tk, config=cfg)
        if not plan.points:
            continue
        v = tk.speed_m_s(cfg.speed_source)
        true = _true_times(plan, targets, tk, v, tk.turn_radius_m(v), rng, run_in_m=cfg.run_in_m, samples=500)
        out.append(plan.t_ub_s / float(np.median(true)))
    return np.array(out)


def test_tight_for_slow_fires_and_looser_as_they_speed_up():
    paper = np.median(tightness("paper", 0.001, 40))
    assert 1.0 <= paper <= 1.01  # the paper's fires against its tanker: T_UB is the flight time
    medians = [np.median(tightness("slow", r, 25, seed=1)) for r in (0.01, 0.15, 0.45)]
    assert 1.0 <= medians[0] <= 1.15
    assert medians[0] < medians[1] < medians[2]


def main(n_plans: int = 200) -> None:
    print("| fire speed / tanker speed | paper tanker | paper tanker, 2700 m run-in | slower tankers (5-20 m/s) |")
    print("|---:|---:|---:|---:|")
    for r in ROWS:
        cells = [np.median(tightness("paper", r, n_plans)), np.median(tightness("paper", r, n_plans, run_in=True)),
                 np.median(tightness("slow", r, n_plans))]
        print(f"| {r} | " + " | ".join(f"{c:.3f}" for c in cells) + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
