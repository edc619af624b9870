"""With ``reachable_rule = "off"`` the planner is today's, bit for bit: run this in two trees
(e.g. main extracted with ``git archive``, and this branch) and compare the printed hashes.

    cd TREE && PYTHONPATH=. python /path/to/bitcmp.py

It hashes the exact ``repr`` of 300 random ``build_waypoint_list`` plans (1-15 tracks, Cases
1-3, with and without a run-in) and of 6 `paper` episodes (myopic, 0.8-greedy): their metrics
and every dispatch in the environment's plan log (without the ``cut`` key this branch adds).
"""

import hashlib

import numpy as np

from contracts.scenario import load_scenario
from planner import LinearGaussianTarget, PlannerConfig, TankerState, build_waypoint_list
from policy.api import load_policy
from policy.discrete_event import FirefightCore
from policy.rollout import run_policy_episode


def main() -> None:
    out = []
    for seed in range(300):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 16))
        ts = [LinearGaussianTarget(i, rng.uniform(0, 1000, 2), rng.normal(0, 0.3, 2),
                                   np.eye(2) * rng.uniform(0.1, 20), np.eye(2) * rng.uniform(0, 0.05),
                                   rng.uniform(0, 0.1)) for i in range(n)]
        sp, r = float(rng.uniform(5, 80)), float(rng.uniform(1, 400))
        tk = TankerState(1, rng.uniform(-800, 0, 2), float(rng.uniform(0, 6.3)), 0.8 * sp, 1.2 * sp, sp, sp / r, r,
                         int(rng.integers(0, 6)), float(rng.uniform(10, 2000)), float(rng.uniform(0, 50)))
        cfg = PlannerConfig(case=int(rng.integers(1, 4)), alpha=float(rng.uniform(0.01, 0.4)),
                            teb_radius_m=float(rng.uniform(5, 100)), run_in_m=float(rng.choice([0.0, 600.0])))
        first = int(rng.integers(n)) if rng.random() < 0.5 else None
        out.append(repr(build_waypoint_list(ts, tk, config=cfg, first_id=first)))
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    for spec in ("myopic", "egreedy:0.8"):
        pol = load_policy(spec, sc)
        for k in range(3):
            m = run_policy_episode(core, 20_001_000 + k, pol, np.random.default_rng([1, k, 99]))
            out.append(repr(m[0]))
            out.append(repr([{key: v for key, v in p.items() if key != "cut"} for p in core.plan_log]))
    print(len(out), hashlib.sha256("\n".join(out).encode()).hexdigest())


if __name__ == "__main__":
    main()
