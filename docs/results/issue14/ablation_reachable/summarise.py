"""Paired differences of the reachable-polygon ablation and the share of lists the rule cut.

    PYTHONPATH=. python docs/results/issue14/ablation_reachable/summarise.py

Reads ``{off,leg,step}/evaluation.json`` (written by ``policy.evaluate``, commands in
EVALUATION.md), replays the same episodes for the cut counts (``policy.calibrate.plan_cuts``:
same world seeds and policy RNG streams) and writes ``ablation.json``; prints the tables.
"""

import json
import math
from pathlib import Path

import numpy as np

from contracts.scenario import load_scenario
from policy.calibrate import plan_cuts

HERE = Path(__file__).parent
VARIANTS = {"off": {}, "leg": {"mission.reachable_rule": "leg"},
            "step": {"mission.reachable_rule": "step", "mission.reachable_dt_s": 10.0}}
METRICS = ("discounted_reward", "t_find_all_s", "t_extinguish_all_s")


def main() -> None:
    res = {v: json.loads((HERE / v / "evaluation.json").read_text()) for v in VARIANTS if (HERE / v).is_dir()}
    trials, seed = res["off"]["trials"], res["off"]["seed"]
    policies = list(res["off"]["policies"])
    out = {"trials": trials, "seed": seed, "variants": VARIANTS, "means": {}, "paired": {}, "cuts": {}}
    for v in res:
        sc = load_scenario("paper", **VARIANTS[v])
        for p in policies:
            g = res[v]["policies"][p]
            out["means"].setdefault(v, {})[p] = {m: (g["mean"][m], g["se"][m]) for m in METRICS}
            out["cuts"].setdefault(v, {})[p] = plan_cuts(sc, p, trials, seed)
            if v == "off":
                continue
            base = res["off"]["policies"][p]["per_trial"]
            d = {}
            for m in METRICS:
                x = np.array(g["per_trial"][m]) - np.array(base[m])
                d[m] = {"mean": float(x.mean()), "se": float(x.std(ddof=1) / math.sqrt(len(x))),
                        "n_differ": int(np.sum(x != 0))}
            out["paired"].setdefault(v, {})[p] = d
    (HERE / "ablation.json").write_text(json.dumps(out, indent=1))
    print("| policy | variant | discounted reward (SE) | find all [s] (SE) | extinguish all [s] (SE) |"
          " paired diff. reward (SE) | lists | cut by the rule | multi-point | points/list |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for p in policies:
        for v in res:
            mm, c = out["means"][v][p], out["cuts"][v][p]
            pd = out["paired"].get(v, {}).get(p)
            r = None if pd is None else pd["discounted_reward"]
            diff = "-" if r is None else f"{r['mean']:+.2f} ({r['se']:.2f})"
            print(f"| {p} | {v} | {mm['discounted_reward'][0]:.2f} ({mm['discounted_reward'][1]:.2f}) | "
                  f"{mm['t_find_all_s'][0]:.0f} ({mm['t_find_all_s'][1]:.0f}) | "
                  f"{mm['t_extinguish_all_s'][0]:.0f} ({mm['t_extinguish_all_s'][1]:.0f}) | {diff} | "
                  f"{c['lists']} | {100 * c['share_reachable']:.1f} % | {100 * c['share_multi_point']:.1f} % | "
                  f"{c['mean_points']:.2f} |")


if __name__ == "__main__":
    main()
