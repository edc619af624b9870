"""In-process A/B of the third policy speed round (branch ``policy-speed3``: the replay update), interleaved.

    PYTHONPATH=. python benchmarks/policy_ab3.py [REPS]

A = ``Learner.loss_on`` as before that round (one ``expected_target_q`` per batch item, the ``b_i`` and
``disc`` tensors from Python lists; kept below), B = this tree's (``Learner.expected_targets``: one compiled
call per batch). In ONE process, alternating block by block (A first in even blocks, B first in odd ones),
CPU thread time per block, 1 torch thread:

* ``updates``: the replay updates of one episode (``Learner.update``) with the shipped checkpoint's learner
  (``sartsa_paper.pt``: team credit, mask_serviced, target expected, explore_return, 48 updates) on the
  ``paper`` scenario; both learners start from the same seed and see the same batches, so their weights
  must stay bit-equal (printed: ``weights_equal``);
* ``episode``: one training-style episode (``run_learning_episode``, epsilon 0.5, no storing; the same code
  in A and B) and ``training_episode`` = episode + updates, what one ``policy.train`` episode costs;
* ``updates_default``: the same for ``TrainConfig()``'s learner (target sarsa, 24 updates).

Prints one JSON line: medians, minima and the median of the per-block ratios A / B.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
import types

import numpy as np
import torch


def _loss_on_before(self, batch: list) -> torch.Tensor:
    """``Learner.loss_on`` at the start of the round (3141b56)."""
    from policy.sartsa import _batch
    x_i = _batch([(b[0], b[1]) for b in batch])
    b_i = torch.tensor([b[2] for b in batch], dtype=torch.float32)
    disc = torch.tensor([0.0 if b[6] else self.gamma ** b[3] for b in batch], dtype=torch.float32)
    with torch.no_grad():
        if self.cfg.target == "expected":
            q_j = torch.tensor([0.0 if b[6] else self.expected_target_q(b[4]) for b in batch], dtype=torch.float32)
        else:
            q_j = self.target(*_batch([(b[4], b[5]) for b in batch]))
        y = b_i + disc * q_j
    return torch.mean((self.net(*x_i) - y) ** 2)


def _stats(a_s: list, b_s: list) -> dict:
    return {"A_median": round(statistics.median(a_s), 4), "B_median": round(statistics.median(b_s), 4),
            "A_min": round(min(a_s), 4), "B_min": round(min(b_s), 4),
            "ratio_median": round(statistics.median(x / y for x, y in zip(a_s, b_s)), 3)}


def main(reps: int) -> dict:
    import policy.sartsa as ps
    from contracts.scenario import load_scenario
    from policy.discrete_event import FirefightCore
    from policy.encoding import MapSpec
    from policy.rollout import run_learning_episode

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    shipped = ps.TrainConfig(episodes=100, credit="team", mask_serviced=True, target="expected",
                             explore_return=True, updates_per_episode=48)
    default = ps.TrainConfig(episodes=100)
    pairs = {}
    for name, cfg in (("shipped", shipped), ("default", default)):
        la = ps.Learner(MapSpec.from_scenario(sc), core.gamma, cfg)
        la.loss_on = types.MethodType(_loss_on_before, la)  # A: the old loss (an instance attribute)
        lb = ps.Learner(MapSpec.from_scenario(sc), core.gamma, cfg)
        pairs[name] = (la, lb, cfg.updates_per_episode)
    replay = ps.ReplayBuffer(40_000, 0)
    rng = np.random.default_rng(0)
    for e in range(4):
        run_learning_episode(core, 10_000_000 + e, pairs["shipped"][1], 1.0, rng, replay.add)
    for la, lb, _ in pairs.values():
        la.eps = lb.eps = 0.5  # the expected target's policy
    n_sh = pairs["shipped"][2]
    batches = [replay.sample(64) for _ in range(n_sh * (reps + 1))]
    for la, lb, n in pairs.values():  # warm-up (and numba loading)
        for learner in (la, lb):
            for b in batches[:n]:
                learner.update(b)
    res = {k: [] for k in ("upd_A", "upd_B", "ep_A", "ep_B", "def_A", "def_B")}
    for r in range(reps):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for key, name in (("upd", "shipped"), ("def", "default")):
            la, lb, n = pairs[name]
            block = batches[n_sh * (r + 1): n_sh * (r + 1) + n]
            for w in order:
                learner = (la, lb)[w]
                t0 = time.thread_time()
                for b in block:
                    learner.update(b)
                res[f"{key}_{'AB'[w]}"].append(time.thread_time() - t0)
        la, lb, _ = pairs["shipped"]
        for w in order:
            t0 = time.thread_time()
            run_learning_episode(core, 10_000_100 + r, (la, lb)[w], 0.5, np.random.default_rng(r), None)
            res[f"ep_{'AB'[w]}"].append(time.thread_time() - t0)
    out = {"reps": reps}
    for name, (la, lb, _) in pairs.items():
        out[f"weights_equal_{name}"] = (
            all(torch.equal(x, y) for x, y in zip(la.net.state_dict().values(), lb.net.state_dict().values()))
            and all(torch.equal(x, y) for x, y in zip(la.target.state_dict().values(), lb.target.state_dict().values()))
            and la.steps == lb.steps)
    tot_a = [x + y for x, y in zip(res["upd_A"], res["ep_A"])]
    tot_b = [x + y for x, y in zip(res["upd_B"], res["ep_B"])]
    out[f"updates_{n_sh}_shipped"] = _stats(res["upd_A"], res["upd_B"])
    out["episode"] = _stats(res["ep_A"], res["ep_B"])
    out["training_episode_shipped"] = _stats(tot_a, tot_b)
    out[f"updates_{pairs['default'][2]}_default"] = _stats(res["def_A"], res["def_B"])
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)), flush=True)
