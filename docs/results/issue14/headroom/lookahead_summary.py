"""Paired look-ahead minus masked myopic, from lookahead.py's JSON files (PREREGISTRATION_LOOKAHEAD.md).

    PYTHONPATH=. python docs/results/issue14/headroom/lookahead_summary.py \
        docs/results/issue14/headroom/lookahead_part*.json
"""

import json
import sys

import numpy as np

METRICS = ("discounted_reward", "t_find_all_s", "t_extinguish_all_s")
GROUPS = {"first 8 worlds (k < 8)": lambda k: k < 8, "replication (8 <= k < 16)": lambda k: 8 <= k < 16,
          "all": lambda k: True}


def main(paths) -> None:
    rows = sorted((r for p in paths for r in json.load(open(p))), key=lambda r: r["world"])
    for name, keep in GROUPS.items():
        rs = [r for r in rows if keep(r["world"])]
        if not rs:
            continue
        print(f"## {name}: {len(rs)} worlds ({', '.join(str(r['world']) for r in rs)})\n")
        print("| metric | masked myopic | look-ahead | paired difference (SE) |\n|---|---:|---:|---:|")
        for m in METRICS:
            a = np.array([r["lookahead"][m] for r in rs])
            b = np.array([r["myopic_masked"][m] for r in rs])
            d = a - b
            se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else float("nan")
            print(f"| {m} | {b.mean():.2f} | {a.mean():.2f} | {d.mean():+.2f} ({se:.2f}) |")
        share = np.mean([r["lookahead"]["changed"] / r["lookahead"]["decisions"] for r in rs])
        print(f"\nDecisions changed: {share:.1%}; CPU {sum(r['wall_s'] for r in rs) / 60:.0f} min.\n")


if __name__ == "__main__":
    main(sys.argv[1:])
