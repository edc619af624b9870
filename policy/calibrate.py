"""Calibrate a scenario with baselines only (issue 14 item 2; protocol in docs/results/CALIBRATION.md).

    python -m policy.calibrate --trials 12 --candidates C0,C1,... --json F     # screening
    python -m policy.calibrate --trials 100 --candidates C1 --full --json F    # confirmation

Each candidate is the ``paper_v1`` scenario with the overrides in :data:`CANDIDATES` (fixed
before any run, in this order). Per candidate: ``policy.evaluate.evaluate`` of the baselines on
the paired evaluation seeds (no learner), plus the share of tanker service in a myopic scout's
exploit cycle from the environment's dispatch log. Criteria (a)-(c) and the all-out gate are
computed by :func:`criteria`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from contracts.scenario import load_scenario

from .api import load_policy
from .discrete_event import EnvConfig, FirefightCore
from .evaluate import EVAL_SEED_BASE, evaluate
from .rollout import run_policy_episode

__all__ = ["CANDIDATES", "criteria", "service_share", "plan_cuts", "main"]

_SLOW_TANKER = {"tankers.cruise_speed_m_s": 30.0, "tankers.v_min_m_s": 20.0, "tankers.v_max_m_s": 40.0}
_FAST_SCOUT = {"scouts.cruise_speed_m_s": 20.0, "scouts.max_speed_m_s": 24.0}
_ONE_TANKER = {"tankers.count": 1, "scouts.count": 4}
_CLOSE = {"tankers.run_in_m": 600.0}
#: Pre-registered candidates (docs/results/CALIBRATION.md), screened in this order.
CANDIDATES: dict[str, dict] = {
    "C0": {},
    "C1": dict(_CLOSE),
    "C2": {**_CLOSE, **_ONE_TANKER},
    "C3": {**_CLOSE, **_SLOW_TANKER},
    "C4": {**_CLOSE, **_FAST_SCOUT},
    "C5": {**_CLOSE, **_ONE_TANKER, **_FAST_SCOUT},
    "C6": {**_CLOSE, **_SLOW_TANKER, **_FAST_SCOUT},
    "C7": {**_CLOSE, "tankers.capacity_drops": 2, "tankers.reload_time_s": 300.0},
}
_C6 = CANDIDATES["C6"]
#: Third round (docs/results/issue14/calibration3/PREREGISTRATION.md): C6 with scarcer tankers, in this order.
CANDIDATES.update({
    "D1": {**_C6, "tankers.capacity_drops": 2},
    "D2": {**_C6, "tankers.reload_time_s": 600.0},
    "D3": {**_C6, "tankers.cruise_speed_m_s": 25.0, "tankers.v_min_m_s": 18.0, "tankers.v_max_m_s": 32.0},
    "D4": {**_C6, "tankers.cruise_speed_m_s": 20.0, "tankers.v_min_m_s": 15.0, "tankers.v_max_m_s": 25.0},
    "D5": {**_C6, "scouts.cruise_speed_m_s": 30.0, "scouts.max_speed_m_s": 36.0},
    "D6": {**_C6, "tankers.run_in_m": 1200.0},
    "D7": {**_C6, "tankers.capacity_drops": 2, "tankers.reload_time_s": 300.0},
    "D8": {**_C6, "tankers.capacity_drops": 1},
})
SCREEN = ["myopic", "egreedy:0.6", "egreedy:0.8", "egreedy:1", "coop"]
FULL = ["myopic", "coop", "egreedy:0", "egreedy:0.2", "egreedy:0.4", "egreedy:0.6", "egreedy:0.8", "egreedy:1"]


def service_share(scenario, trials: int, seed: int, env: EnvConfig | None = None) -> dict:
    """Myopic's exploit cycles: median of (wait + T_UB) / (travel + observe + wait + T_UB) over
    every dispatched exploit of ``trials`` evaluation worlds, and the parts' medians."""
    core = FirefightCore(scenario, env)
    pol = load_policy("myopic", scenario)
    rows = []
    for k in range(trials):
        run_policy_episode(core, EVAL_SEED_BASE + 1000 * seed + k, pol, np.random.default_rng([seed, k, 99]))
        rows += [p for p in core.plan_log if p.get("t_ub_s") is not None]
    if not rows:
        return {"share": 0.0, "n": 0}
    tub = np.array([r["t_ub_s"] for r in rows])
    wait = np.array([r["wait_s"] for r in rows])
    cyc = np.array([r["travel_s"] + r["observe_s"] for r in rows]) + wait + tub
    return {"share": float(np.median((wait + tub) / cyc)), "n": len(rows), "t_ub_median_s": float(np.median(tub)),
            "wait_median_s": float(np.median(wait)), "travel_median_s": float(np.median([r["travel_s"] for r in rows])),
            "cycle_median_s": float(np.median(cyc))}


def plan_cuts(scenario, spec: str, trials: int, seed: int, env: EnvConfig | None = None) -> dict:
    """Why the dispatched waypoint lists of ``spec`` on ``trials`` evaluation worlds stopped
    growing (the planner's ``cut_reason``, counted over the lists a tanker flew), the same
    episodes as ``policy.evaluate`` (world seeds and policy RNG streams)."""
    core = FirefightCore(scenario, env)
    pol = load_policy(spec, scenario)
    rows = []
    for k in range(trials):
        run_policy_episode(core, EVAL_SEED_BASE + 1000 * seed + k, pol, np.random.default_rng([seed, k, 99]))
        rows += [p for p in core.plan_log if p.get("t_ub_s") is not None]
    cuts: dict[str, int] = {}
    for r in rows:
        cuts[str(r.get("cut"))] = cuts.get(str(r.get("cut")), 0) + 1
    n = len(rows)
    return {"lists": n, "cut": cuts, "share_reachable": cuts.get("reachable", 0) / n if n else 0.0,
            "share_multi_point": sum(r["n_points"] >= 2 for r in rows) / n if n else 0.0,
            "mean_points": float(np.mean([r["n_points"] for r in rows])) if n else 0.0}


def criteria(res: dict, share: dict) -> dict:
    """(a), (b), (c) and the all-out gate of CALIBRATION.md from an evaluation and a share."""
    P = res["policies"]
    eg = {s: P[s] for s in P if s.startswith("egreedy:")}
    best = max(eg, key=lambda s: eg[s]["mean"]["discounted_reward"])
    e8, my = P["egreedy:0.8"], P["myopic"]
    a = e8["mean"]["discounted_reward"] >= eg[best]["mean"]["discounted_reward"] - eg[best]["se"]["discounted_reward"]
    gap = my["mean"]["discounted_reward"] - e8["mean"]["discounted_reward"]
    b = (e8["mean"]["t_find_all_s"] < my["mean"]["t_find_all_s"]
         and my["mean"]["t_extinguish_all_s"] < e8["mean"]["t_extinguish_all_s"] and abs(gap) <= 2.0)
    c = share["share"] >= 1.0 / 3.0
    out_frac = 1.0 - my["censored"]["t_extinguish_all_s"] / res["trials"]
    return {"a": bool(a), "b": bool(b), "c": bool(c), "gate": bool(out_frac >= 0.5), "best_egreedy": best,
            "reward_gap_myopic_minus_e08": gap, "myopic_all_out_fraction": out_frac,
            "n_met": int(a) + int(b) + int(c)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m policy.calibrate", description=__doc__.split("\n")[0])
    ap.add_argument("--candidates", default=",".join(c for c in CANDIDATES if c.startswith("C")))
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--full", action="store_true", help="the whole epsilon sweep (confirmation)")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.candidates.split(",") if c.strip()]
    unknown = [c for c in names if c not in CANDIDATES]
    if unknown or not names:
        ap.error(f"unknown candidate(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(CANDIDATES)}")
    if args.trials < 2:
        ap.error("--trials must be at least 2 (the criteria use standard errors)")
    out = json.loads(args.json.read_text()) if args.json.is_file() else {}
    for name in names:
        sc = load_scenario("paper_v1", **CANDIDATES[name])
        res = evaluate(sc, FULL if args.full else SCREEN, args.trials, args.seed, quiet=True)
        share = service_share(sc, args.trials, args.seed)
        crit = criteria(res, share)
        out[name] = {"overrides": CANDIDATES[name], "trials": args.trials, "share": share, "criteria": crit,
                     "means": {s: v["mean"] for s, v in res["policies"].items()},
                     "se": {s: v["se"] for s, v in res["policies"].items()},
                     "censored": {s: v["censored"] for s, v in res["policies"].items()},
                     "episode_wall_s": {s: v["episode_wall_s"] for s, v in res["policies"].items()}}
        args.json.write_text(json.dumps(out, indent=1, default=lambda o: None if isinstance(o, float) and
                                        not math.isfinite(o) else o))
        m = out[name]["means"]
        print(name, crit, {s: round(v["discounted_reward"], 2) for s, v in m.items()}, "share",
              round(share["share"], 3), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
