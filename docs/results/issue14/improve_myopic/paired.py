"""Paired differences (mean, SE of the paired difference, z) between the policies of a policy.evaluate JSON.

PYTHONPATH=. python docs/results/issue14/improve_myopic/paired.py EVALUATION_JSON ARM[,ARM...] REF[,REF...]
PYTHONPATH=. python docs/results/issue14/improve_myopic/paired.py --goal EVALUATION_JSON CANDIDATE
(the second: the issue's goal table for CANDIDATE, whose report names the shipped checkpoint as reference)
"""

import json
import sys

import numpy as np

METRICS = ("discounted_reward", "t_find_all_s", "t_extinguish_all_s")


def main(path: str, arms: str, refs: str) -> None:
    pol = json.load(open(path))["policies"]
    print("| arm | reference | metric | arm - reference (SE) | z |")
    print("|---|---|---|---|---|")
    for a in arms.split(","):
        for r in refs.split(","):
            for m in METRICS:
                x = np.asarray(pol[a]["per_trial"][m]) - np.asarray(pol[r]["per_trial"][m])
                se = x.std(ddof=1) / np.sqrt(len(x))
                print(f"| {a} | {r} | {m} | {x.mean():+.2f} ({se:.2f}) | {x.mean() / se:+.1f} |")




def goal_table(path: str, candidate: str) -> None:
    """The pre-registered verdict of ``candidate`` (policy.evaluate.verdict: right direction, Tukey and Holm-MWU
    p < 0.001) against the best epsilon-greedy, 0.8-greedy, myopic and coop of the same evaluation."""
    from policy.evaluate import add_stats, best_egreedy, verdict

    res = json.load(open(path))
    add_stats(res, candidate)
    opps = list(dict.fromkeys(o for o in (best_egreedy(res), "egreedy:0.8", "myopic", "coop") if o in res["policies"]))
    print("| metric | opponent | difference | right direction | Tukey p | MWU-Holm p | beats (p < 0.001) |")
    print("|---|---|---|---|---|---|---|")
    for r in verdict(res, candidate, opps):
        print(f"| {r['metric']} | {r['opponent']} | {r['diff']:+.2f} | {'yes' if r['right_direction'] else 'no'} | "
              f"{r['p_tukey']:.2g} | {r['p_mwu_holm']:.2g} | {'yes' if r['beats'] else 'no'} |")


if __name__ == "__main__":
    if sys.argv[1] == "--goal":
        goal_table(*sys.argv[2:4])
    else:
        main(*sys.argv[1:4])
