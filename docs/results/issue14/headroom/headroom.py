"""How much better than masked myopic can one decision be? (PREREGISTRATION.md, part 1)

    PYTHONPATH=. python docs/results/issue14/headroom/headroom.py \
        logs/issue14/headroom/part0.pkl logs/issue14/headroom/part1.pkl

Reads ``rollout_data.py``'s pickles and prints the Markdown report (HEADROOM.md).
"""

import pickle
import sys
from collections import defaultdict

import numpy as np
from scipy import stats

REPS_DOF = 3  # rollout_data.REPS - 1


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


def _best(d: np.ndarray) -> tuple[int, float, float, bool]:
    """The best option's row, mean advantage and SE, and whether it beats the base by more than 2 SE."""
    m = d.mean(1)
    se = d.std(1, ddof=1) / np.sqrt(d.shape[1])
    i = int(np.argmax(m))
    return i, m[i], se[i], bool(m[i] > 2 * se[i] and m[i] > 0)


def report(states: list[dict], meta: dict) -> str:
    every = meta["every"]
    per_world = defaultdict(float)
    worlds = sorted({s["world"] for s in states})
    best, best_se, sig, n_opt, early = [], [], 0, [], []
    kinds = defaultdict(int)
    cv, passes = [], []
    for s in states:
        d = advantages(s)
        i, m_i, se_i, passed = _best(d)
        best.append(m_i)
        best_se.append(se_i)
        n_opt.append(len(s["options"]))
        passes.append(passed)
        if passed:
            sig += 1
            a = s["options"][i]
            own = a > 0 and s["inp"].fires[a - 1].found_by == s["inp"].agent_index
            kinds[("explore" if a == 0 else ("a younger own fire" if own else "another scout's fire"))
                  + " instead of " + ("exploring" if s["base"] == 0 else "its oldest own fire")] += 1
        cv.append(cross_validated(d))
        per_world[s["world"]] += every * cv[-1]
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
    return "\n".join(L + [""] + post_hoc(states, np.array(cv), np.array(passes))) + "\n"


def post_hoc(states: list[dict], cv: np.ndarray, passes: np.ndarray) -> list[str]:
    """Added after the figures above were seen (not pre-registered): how large are the true advantages?
    ``cv``, ``passes``: per state, the cross-validated gain and the 2-SE pass of :func:`report`."""
    y, se2, chance = [], [], []
    p = stats.t.sf(2.0, REPS_DOF)  # one option's mean passing 2 SE by chance (t law, 4 replicates)
    for s in states:
        d = advantages(s)
        keep = [j for j, a in enumerate(s["options"]) if a != s["base"]]
        y += list(d[keep].mean(1))
        se2 += list(d[keep].var(1, ddof=1) / d.shape[1])
        chance.append(1.0 - (1.0 - p) ** len(keep))
    y, se2 = np.array(y), np.array(se2)
    ex = y**2 - se2  # unbiased for the squared true advantage of each (state, option)
    return ["## Added after the results (not pre-registered)", "",
            f"- Each of the {len(y)} (state, option) pairs: mean squared measured advantage {np.mean(y**2):.3f}, "
            f"of which the replicates' noise (mean SE^2) is {se2.mean():.3f}. The excess, {ex.mean():.3f} "
            f"(SE {ex.std(ddof=1) / np.sqrt(len(ex)):.3f}) points^2, estimates the mean squared TRUE advantage: "
            f"an RMS of {np.sqrt(max(ex.mean(), 0.0)):.2f} points per option and state.",
            f"- The mean advantage of leaving masked myopic's choice is {y.mean():+.3f} "
            f"(SE {y.std(ddof=1) / np.sqrt(len(y)):.3f}) points: on average the other options are worse.",
            f"- With 4 replicates a 2-SE pass has the t law with 3 degrees of freedom: by chance alone "
            f"{np.mean(chance):.1%} of these states would show one (observed above: "
            f"{passes.mean():.1%}). That count is no evidence of improvable states.",
            f"- Per state, the cross-validated gain is {cv.mean():+.4f} (SE {cv.std(ddof=1) / np.sqrt(len(cv)):.4f}) "
            "points; the per-episode figure above is this times 15 times the states per world."]


if __name__ == "__main__":
    st, me = load(sys.argv[1:])
    print(report(st, me))
