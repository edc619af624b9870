"""Where the greedy policy of a net trained on myopic's behaviour leaves myopic (a diagnostic).

    PYTHONPATH=. python docs/results/issue14/improve_myopic/agreement.py CHECKPOINT [CHECKPOINT ...]

Myopic flies 10 worlds (seeds 20_000_000 + k, k < 10, as decision_mix.py). At each of its decisions
the net's greedy choice is compared with myopic's choice among the options the net allows (its mask:
no fire with a drop in flight; this is the behaviour `--behaviour myopic --mask-serviced` trains on):
how often they agree, and, where they do not, what the net would do instead, with the Q margin it
sees for that change (Q(net's choice) - Q(myopic's choice), in reward points: Q is in units of 100).
"""

import sys

import numpy as np

from contracts.scenario import load_scenario
from policy.api import load_policy
from policy.baselines import Myopic
from policy.discrete_event import FirefightCore

N_WORLDS = 10


def agreement(sc, spec: str) -> dict:
    pol = load_policy(spec, sc)
    core = FirefightCore(sc)
    rng = np.random.default_rng(0)
    n = agree = 0
    kinds = {"explore instead of an own fire": 0, "another scout's fire instead of exploring": 0,
             "another scout's fire instead of an own fire": 0, "a younger own fire": 0,
             "an own fire instead of exploring": 0}
    margins = []
    for k in range(N_WORLDS):
        core.reset(20_000_000 + k)
        while not core.done:
            inp = core.observation_input()
            a = pol.act(inp, rng)
            m = Myopic.choose(inp, pol.last_allowed())
            n += 1
            if a == m:
                agree += 1
            else:
                q = pol.last_q_values
                margins.append(100.0 * float(q[a] - q[m]))
                own = a > 0 and inp.fires[a - 1].found_by == inp.agent_index
                if a == 0:
                    kinds["explore instead of an own fire"] += 1
                elif m == 0:
                    kind = "an own fire instead of exploring" if own else "another scout's fire instead of exploring"
                    kinds[kind] += 1
                else:
                    kinds["a younger own fire" if own else "another scout's fire instead of an own fire"] += 1
            core.step(Myopic.choose(inp))
    return {"decisions": n, "agree": agree / n, "kinds": {k: v / n for k, v in kinds.items()},
            "margin_median": float(np.median(margins)) if margins else 0.0,
            "margin_p90": float(np.percentile(margins, 90)) if margins else 0.0}


def main(specs) -> None:
    sc = load_scenario("paper")
    for spec in specs:
        r = agreement(sc, spec)
        print(f"## {spec}\n\n{r['decisions']} myopic decisions; the net's greedy choice agrees in {r['agree']:.1%}.\n")
        print("| the net would take | share of all decisions |\n|---|---:|")
        for k, v in r["kinds"].items():
            print(f"| {k} | {v:.1%} |")
        print(f"\nQ margin of a disagreement [reward points]: median {r['margin_median']:.3f}, "
              f"p90 {r['margin_p90']:.3f}\n")


if __name__ == "__main__":
    main(sys.argv[1:])
