"""In-process A/B of the fifth policy speed round (branch ``policy-predict``: the Python of ``SartsaPolicy.act``).

    PYTHONPATH=. python benchmarks/policy_ab5.py [REPS]

A = ``SartsaPolicy.q_values`` / ``act`` as before that round (copied below, commit 115be38): every call checks
the map's cell count, looks the net's encoder up and compares its map (``featurize_for``), builds a
``Features`` record, checks the n_obs guard's condition, and a net trained without the planner's pose gets a
copy of the input with every tanker's heading None (``dataclasses.replace``); then the encoder kernel, Q and
the mask and argmax as separate calls. B = this tree's ``SartsaPolicy`` (``act``: one compiled call,
``policy.api._act_kernel``).
Each side loads its own copy of the checkpoint. The inputs are recorded first (greedy episodes of the
``paper`` scenario, ``FirefightCore``), then both sides decide on the SAME inputs, episode by episode, A first
in even blocks and B first in odd ones, CPU thread time of all of one episode's ``act`` calls. Every
decision's action and Q bytes must be equal (printed: ``identical``).

Cases: ``paper`` (the shipped ``sartsa_paper.pt``: mask_serviced, explore_return, planner features) and
``paper_v1_on_paper`` (``sartsa_paper_v1.pt``, an old checkpoint without planner features, on the same
scenario's inputs, whose tankers carry a pose). Prints one JSON line: per case the medians of the per-episode
seconds, minima, and the median of the per-block ratios A / B.
"""

from __future__ import annotations

import dataclasses
import json
import statistics
import sys
import time

import numpy as np
import torch


def _before_class():
    from policy.api import PolicyError, SartsaPolicy
    from policy.encoding import SERVICED_COLUMN, allowed_options
    from policy.sartsa import featurize_for, greedy_action

    class Before(SartsaPolicy):
        """``SartsaPolicy`` with ``q_values``, ``act`` and ``last_allowed`` as at commit 115be38."""

        _last_features = None  # a plain attribute again (shadows this tree's property)

        def _features(self, inp):
            return featurize_for(self.net, inp, self.team, self.explore_return)

        def q_values(self, inp):
            if inp.map.n_cells != self.n_cells:
                raise PolicyError(f"policy was trained on {self.n_cells} cells, the map has {inp.map.n_cells}")
            if not self.planner_features and any(tk.heading_rad is not None for tk in inp.tankers):
                inp = dataclasses.replace(inp, tankers=tuple(dataclasses.replace(tk, heading_rad=None)
                                                             for tk in inp.tankers))
            f = self._last_features = self._features(inp)
            if (self.net._fast_encoder.n_obs > self.net.n_obs and len(f.obs_index)
                    and int(f.obs_index.max()) >= self.net.n_obs):
                raise PolicyError(f"policy's {self.net.encoder} input has {self.net.n_obs} entries; this map "
                                  "needs more")
            return self._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)

        def last_allowed(self):
            return allowed_options(self._last_features.f, self.mask_serviced)

        def act(self, inp, rng):
            q = self.q_values(inp)
            self.last_q_values = q
            if not self.mask_serviced or not self._last_features.f[1:, SERVICED_COLUMN].any():
                return int(q.argmax())
            return greedy_action(q, allowed_options(self._last_features.f, True))

    return Before


def _stats(a_s: list, b_s: list) -> dict:
    return {"A_median": round(statistics.median(a_s), 5), "B_median": round(statistics.median(b_s), 5),
            "A_min": round(min(a_s), 5), "B_min": round(min(b_s), 5),
            "ratio_median": round(statistics.median(x / y for x, y in zip(a_s, b_s)), 3)}


def main(reps: int, n_episodes: int = 4) -> dict:
    from contracts.scenario import load_scenario
    from policy.api import CHECKPOINT_DIR, SartsaPolicy, load_checkpoint
    from policy.discrete_event import FirefightCore
    from policy.durations import TeamModel

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    team = TeamModel.from_scenario(sc)
    before = _before_class()
    core = FirefightCore(sc)
    rng = np.random.default_rng(0)  # unused by a greedy policy
    net, meta = load_checkpoint(CHECKPOINT_DIR / "sartsa_paper.pt")
    rec = SartsaPolicy(net, team, meta)
    episodes = []
    for k in range(n_episodes):
        core.reset(30_000_700 + k)
        inps = []
        while not core.done:
            inp = core.observation_input()
            inps.append(inp)
            core.step(rec.act(inp, rng))
        episodes.append(inps)
    out = {"reps": reps, "episodes": n_episodes, "decisions": sum(map(len, episodes))}
    for case, ck in (("paper", "sartsa_paper.pt"), ("paper_v1_on_paper", "sartsa_paper_v1.pt")):
        pols = []
        for cls in (before, SartsaPolicy):
            net, meta = load_checkpoint(CHECKPOINT_DIR / ck)
            pols.append(cls(net, team, meta))
        same = True
        for inps in episodes:  # the check (and a warm-up of both sides)
            for inp in inps:
                a_a, a_b = pols[0].act(inp, rng), pols[1].act(inp, rng)
                same &= (a_a == a_b and pols[0].last_q_values.tobytes() == pols[1].last_q_values.tobytes()
                         and pols[0].last_allowed().tobytes() == pols[1].last_allowed().tobytes())
        times = ([], [])
        for r in range(reps):
            for e, inps in enumerate(episodes):
                order = (0, 1) if (r * len(episodes) + e) % 2 == 0 else (1, 0)
                for w in order:
                    act = pols[w].act
                    t0 = time.thread_time()
                    for inp in inps:
                        act(inp, rng)
                    times[w].append(time.thread_time() - t0)
        out[case] = {"identical": bool(same), **_stats(*times),
                     "us_per_decision_A": round(1e6 * sum(times[0]) / (reps * out["decisions"]), 2),
                     "us_per_decision_B": round(1e6 * sum(times[1]) / (reps * out["decisions"]), 2)}
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)), flush=True)
