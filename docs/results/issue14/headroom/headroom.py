"""How much better than masked myopic can one decision be? (PREREGISTRATION.md, part 1)

    PYTHONPATH=. python docs/results/issue14/headroom/headroom.py \
        logs/issue14/headroom/part0.pkl logs/issue14/headroom/part1.pkl

Reads ``rollout_data.py``'s pickles and prints the Markdown report (HEADROOM.md).
"""

import pickle
import sys
from collections import defaultdict

import numpy as np


def load(paths) -> tuple[list[dict], dict]:
    states, metas = [], []
    for p in paths:
        d = pickle.loads(open(p, "rb").read())
        states += d["states"]
        metas.append(d["meta"])
    return states, metas[0]


def advantages(s: dict) -> np.ndarray:
    """(n_options, reps) paired samples G[a, r] - G[base, r] (the base's row is 0)."""
    return s["G"] - s["G"][s["options"].index(s["base"])]


def cross_validated(d: np.ndarray) -> float:
    """Choose on replicates {0, 1}, score on {2, 3}, and the other way round (the base's row is 0)."""
    reps = d.shape[1]
    half = reps // 2
    a, b = d[:, :half].mean(1), d[:, half:].mean(1)
    return 0.5 * (b[int(np.argmax(a))] + a[int(np.argmax(b))])


def report(states: list[dict], meta: dict) -> str:
    every = meta["every"]
    per_world = defaultdict(float)
    worlds = sorted({s["world"] for s in states})
    best, best_se, sig, n_opt, early = [], [], 0, [], []
    kinds = defaultdict(int)
    for s in states:
        d = advantages(s)
        m = d.mean(1)
        se = d.std(1, ddof=1) / np.sqrt(d.shape[1])
        i = int(np.argmax(m))
        best.append(m[i])
        best_se.append(se[i])
        n_opt.append(len(s["options"]))
        if m[i] > 2 * se[i] and m[i] > 0:
            sig += 1
            a = s["options"][i]
            own = a > 0 and s["inp"].fires[a - 1].found_by == s["inp"].agent_index
            kinds[("explore" if a == 0 else ("an own fire" if own else "another scout's fire"))
                  + " instead of " + ("exploring" if s["base"] == 0 else "its own fire")] += 1
        per_world[s["world"]] += every * cross_validated(d)
        early.append(s["t_s"] < 6000.0)
    h = np.array([per_world[w] for w in worlds])
    h_se = h.std(ddof=1) / np.sqrt(len(h))
    best, best_se, early = np.array(best), np.array(best_se), np.array(early)
    reward = np.array([next(s["episode_reward"] for s in states if s["world"] == w) for w in worlds])
    L = [f"# Headroom above masked myopic on `{meta['scenario']}` (paired rollouts)", "",
         f"{len(worlds)} worlds, {len(states)} sampled states (one decision in {every} with more than one allowed "
         f"option), {meta['reps']} replicates per option. Masked myopic's mean reward on these worlds: "
         f"{reward.mean():.2f}. Options per sampled state: median {np.median(n_opt):.0f}, max {max(n_opt)}.", "",
         "| | value |", "|---|---:|",
         f"| best option's advantage over masked myopic's choice, mean over states [points] | {best.mean():.3f} |",
         f"| same, median | {np.median(best):.3f} |",
         f"| states where the best option is better by more than 2 SE | {sig} ({sig / len(states):.1%}) |",
         f"| of them before t = 6000 s | {int(((best > 2 * best_se) & (best > 0) & early).sum())} |",
         f"| **cross-validated one-step headroom [points per episode]** | **{h.mean():.2f} (SE {h_se:.2f})** |",
         f"| same, median over worlds | {np.median(h):.2f} |", "",
         "The best option's mean is biased upwards (the maximum of noisy means); the cross-validated figure is "
         "not: it chooses on two replicates and scores on the other two (PREREGISTRATION.md).", "",
         "Significant improvements by kind (best option more than 2 SE above masked myopic's choice):", "",
         "| change | states |", "|---|---:|"]
    L += [f"| {k} | {v} |" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    st, me = load(sys.argv[1:])
    print(report(st, me))
