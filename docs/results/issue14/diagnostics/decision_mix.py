"""Decision mix of the shipped learner, its predecessor, myopic and coop on `paper` (a diagnostic).

    PYTHONPATH=. python docs/results/issue14/diagnostics/decision_mix.py [POLICY ...]

(no argument: the four policies of decision_mix.md)

10 worlds (seeds 20_000_000 + k, k < 10), greedy, per decision: explore or exploit; explore while a
known fire has no drop in flight; and whether an exploit goes to the fire nearest the deciding scout,
and to a fire that scout found itself (myopic's rule: its own oldest find, else explore).
"""

import sys

import numpy as np

from contracts.scenario import load_scenario
from policy.api import load_policy
from policy.discrete_event import FirefightCore

SPECS = ("policy/checkpoints/sartsa_paper.pt", "policy/checkpoints/sartsa_paper_run6000.pt", "myopic", "coop")
N_WORLDS = 10


def decision_mix(sc, spec: str) -> dict:
    pol = load_policy(spec, sc)
    core = FirefightCore(sc)
    rng = np.random.default_rng(0)
    n = explore = explore_free = exploit = nearest = own = 0
    rewards = []
    for k in range(N_WORLDS):
        core.reset(20_000_000 + k)
        while not core.done:
            inp = core.observation_input()
            a = pol.act(inp, rng)
            n += 1
            if a == 0:
                explore += 1
                explore_free += any(not fr.being_serviced for fr in inp.fires)
            else:
                exploit += 1
                pe, pn = inp.scouts_e_n[inp.agent_index]
                d = [np.hypot(fr.e_m - pe, fr.n_m - pn) for fr in inp.fires]
                nearest += int(np.argmin(d)) == a - 1
                own += inp.fires[a - 1].found_by == inp.agent_index
            core.step(a)
        rewards.append(core.metrics().discounted_reward)
    return {"decisions_per_episode": n / N_WORLDS, "explore": explore / n, "explore_with_free_fire": explore_free / n,
            "exploit_nearest": nearest / max(exploit, 1), "exploit_own": own / max(exploit, 1),
            "reward": float(np.mean(rewards))}


def main(specs=SPECS) -> None:
    sc = load_scenario("paper")
    print("| policy | decisions / episode | explore | explore while a known fire has no drop in flight "
          "| exploit goes to the nearest fire | exploit goes to its own find | mean reward |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for spec in specs:
        r = decision_mix(sc, spec)
        print(f"| {spec} | {r['decisions_per_episode']:.0f} | {r['explore']:.2f} | {r['explore_with_free_fire']:.2f} "
              f"| {r['exploit_nearest']:.2f} | {r['exploit_own']:.2f} | {r['reward']:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1:] or SPECS)
