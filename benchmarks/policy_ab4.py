"""In-process A/B of the fourth policy speed round (branch ``policy-speed4``: contiguous replay storage), interleaved.

    PYTHONPATH=. python benchmarks/policy_ab4.py [REPS]

A = the update as before that round: ``ReplayBuffer.sample`` (a list of items) and ``Learner.loss_on`` of
that time (kept below: ``_batch`` and ``_stack_all`` stack 2 x 64 items with many small ``np.concatenate``).
B = this tree's: ``ReplayBuffer.sample_batch`` gathers the same items' arrays from the buffer's contiguous
copy (which first takes in the items added since the last batch). Each side has its own learner and buffer,
seeded alike, so both fly the same episodes, store the same items, draw the same batches and must keep
bit-equal weights (printed: ``weights_equal``). In ONE process, alternating block by block (A first in even
blocks, B first in odd ones), CPU thread time, 1 torch thread, one block =

* ``episode``: one training episode of the side's learner (``run_learning_episode``, epsilon 0.5, storing
  into the side's buffer; the same code in A and B except the buffer's bookkeeping),
* ``updates``: then the episode's replay updates (``Learner.update``), as ``policy.train`` runs them;
* ``training_episode`` = episode + updates, what one ``policy.train`` episode costs.

For the shipped checkpoint's learner (team credit, mask_serviced, target expected, explore_return, 48 updates)
and ``TrainConfig()``'s (target sarsa, 24 updates) on the ``paper`` scenario. Prints one JSON line: medians,
minima and the median of the per-block ratios A / B.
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
    """``Learner.loss_on`` at the start of the round (c52bfa3)."""
    from policy.sartsa import _batch
    n = len(batch)
    x_i = _batch([(b[0], b[1]) for b in batch])
    b_i = torch.from_numpy(np.fromiter((b[2] for b in batch), dtype=np.float32, count=n))
    disc = torch.from_numpy(np.fromiter((0.0 if b[6] else self.gamma ** b[3] for b in batch), dtype=np.float32,
                                        count=n))
    with torch.no_grad():
        if self.cfg.target == "expected":
            done = np.fromiter((b[6] for b in batch), dtype=bool, count=n)
            q_j = torch.from_numpy(self.expected_targets([b[4] for b in batch], done).astype(np.float32))
        else:
            q_j = self.target(*_batch([(b[4], b[5]) for b in batch]))
        y = b_i + disc * q_j
    return torch.mean((self.net(*x_i) - y) ** 2)


def _stats(a_s: list, b_s: list) -> dict:
    return {"A_median": round(statistics.median(a_s), 4), "B_median": round(statistics.median(b_s), 4),
            "A_min": round(min(a_s), 4), "B_min": round(min(b_s), 4),
            "ratio_median": round(statistics.median(x / y for x, y in zip(a_s, b_s)), 3)}


def _equal(la, lb) -> bool:
    return (all(torch.equal(x, y) for x, y in zip(la.net.state_dict().values(), lb.net.state_dict().values()))
            and all(torch.equal(x, y) for x, y in zip(la.target.state_dict().values(),
                                                       lb.target.state_dict().values()))
            and la.steps == lb.steps)


def main(reps: int) -> dict:
    import policy.sartsa as ps
    from contracts.scenario import load_scenario
    from policy.discrete_event import FirefightCore
    from policy.encoding import MapSpec
    from policy.rollout import run_learning_episode

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    configs = {"shipped": ps.TrainConfig(episodes=100, credit="team", mask_serviced=True, target="expected",
                                         explore_return=True, updates_per_episode=48),
               "default": ps.TrainConfig(episodes=100)}
    sides = {}
    for name, cfg in configs.items():
        pair = []
        for w in range(2):
            learner = ps.Learner(MapSpec.from_scenario(sc), core.gamma, cfg)
            replay = ps.ReplayBuffer(cfg.replay_capacity, 0)
            if w == 0:  # A: the old loss (an instance attribute) on sampled item lists
                learner.loss_on = types.MethodType(_loss_on_before, learner)
                draw = replay.sample
            else:
                draw = replay.sample_batch
            pair.append((learner, replay, draw, np.random.default_rng(0)))
        sides[name] = pair
    for name, pair in sides.items():  # fill the buffers, then warm up (numba loading, first arena build)
        for learner, replay, draw, rng in pair:
            for e in range(4):
                run_learning_episode(core, 10_000_000 + e, learner, 1.0, rng, replay.add)
            for _ in range(configs[name].updates_per_episode):
                learner.update(draw(64))
    res = {f"{k}_{name}_{s}": [] for k in ("ep", "upd") for name in sides for s in "AB"}
    for r in range(reps):
        order = (0, 1) if r % 2 == 0 else (1, 0)
        for name, pair in sides.items():
            for w in order:
                learner, replay, draw, rng = pair[w]
                t0 = time.thread_time()
                run_learning_episode(core, 10_000_100 + r, learner, 0.5, rng, replay.add)
                t1 = time.thread_time()
                for _ in range(configs[name].updates_per_episode):
                    learner.update(draw(64))
                t2 = time.thread_time()
                res[f"ep_{name}_{'AB'[w]}"].append(t1 - t0)
                res[f"upd_{name}_{'AB'[w]}"].append(t2 - t1)
    out = {"reps": reps}
    for name, pair in sides.items():
        n_upd = configs[name].updates_per_episode
        out[f"weights_equal_{name}"] = _equal(pair[0][0], pair[1][0])
        out[f"replay_len_{name}"] = len(pair[1][1])
        out[f"updates_{n_upd}_{name}"] = _stats(res[f"upd_{name}_A"], res[f"upd_{name}_B"])
        out[f"episode_{name}"] = _stats(res[f"ep_{name}_A"], res[f"ep_{name}_B"])
        out[f"training_episode_{name}"] = _stats(
            [x + y for x, y in zip(res[f"ep_{name}_A"], res[f"upd_{name}_A"])],
            [x + y for x, y in zip(res[f"ep_{name}_B"], res[f"upd_{name}_B"])])
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)), flush=True)
