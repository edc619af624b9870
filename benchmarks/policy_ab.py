"""In-process A/B of the second policy speed round (branch ``policy-speed2``), finely interleaved.

    PYTHONPATH=. python benchmarks/policy_ab.py [REPS]

A = the code before that round, B = this tree, in ONE process, alternating block by block (so that the
load of a shared machine hits both alike), CPU thread time per block:

* 24 replay updates (``Learner.update``): A with ``torch.optim.SparseAdam`` and the ``np.stack`` batch
  builder, B with ``policy.optim.RowSparseAdam`` and ``policy.sartsa._batch``. Both learners start
  from the same seed and see the same batches; their weights must stay bit-equal (printed).
* one training-style episode (``run_learning_episode``, epsilon 0.5, no storing): A with the readable
  Python Dubins forms (``planner.dubins.dubins_length_py`` / ``dubins_to_point_py``) in the planner and
  the environment, B with the compiled ones (bit-equal: same plans).

Prints one JSON line: medians, minima and the median of the per-block ratios A / B.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np
import torch


def _stack_batch(pairs):
    """``policy.sartsa._batch`` before the concatenate version (58a9d63)."""
    idx = [p.obs_index for p, _ in pairs]
    lens = np.fromiter((len(i) for i in idx), dtype=np.int64, count=len(idx))
    offs = np.concatenate([[0], np.cumsum(lens)[:-1]])
    return (torch.from_numpy(np.concatenate(idx)), torch.from_numpy(offs),
            torch.from_numpy(np.concatenate([p.obs_value for p, _ in pairs])),
            torch.from_numpy(np.stack([p.g for p, _ in pairs])),
            torch.from_numpy(np.array([p.cells[a] for p, a in pairs], dtype=np.int64)),
            torch.from_numpy(np.stack([p.f[a] for p, a in pairs])))


def main(reps: int) -> dict:
    import planner.dubins as dub
    import planner.waypoints as wp
    import policy.discrete_event as de
    import policy.sartsa as ps
    from contracts.scenario import load_scenario
    from policy.discrete_event import FirefightCore
    from policy.encoding import MapSpec
    from policy.rollout import run_learning_episode

    new_batch = ps._batch

    def use(a: bool) -> None:
        ps._batch = _stack_batch if a else new_batch
        fl, fp = (dub.dubins_length_py, dub.dubins_to_point_py) if a else (dub.dubins_length, dub.dubins_to_point)
        wp.dubins_length, wp.dubins_to_point, de.dubins_to_point = fl, fp, fp

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    cfg = ps.TrainConfig(episodes=100, warmup_transitions=500)
    core = FirefightCore(sc)
    la = ps.Learner(MapSpec.from_scenario(sc), core.gamma, cfg)
    la.opt_sparse = torch.optim.SparseAdam([la.net.obs.weight, la.net.act.weight], lr=cfg.lr)
    lb = ps.Learner(MapSpec.from_scenario(sc), core.gamma, cfg)
    replay = ps.ReplayBuffer(cfg.replay_capacity, 0)
    rng = np.random.default_rng(0)
    try:
        for e in range(3):
            run_learning_episode(core, 10_000_000 + e, lb, 1.0, rng, replay.add)
        batches = [replay.sample(cfg.batch_size) for _ in range(24 * (reps + 1))]
        for learner, a in ((la, True), (lb, False)):  # warm-up (and numba loading)
            use(a)
            for b in batches[:24]:
                learner.update(b)
        res = {k: [] for k in ("upd_A", "upd_B", "ep_A", "ep_B")}
        for r in range(reps):
            order = (True, False) if r % 2 == 0 else (False, True)
            block = batches[24 * (r + 1): 24 * (r + 2)]
            for a in order:
                use(a)
                learner = la if a else lb
                t0 = time.thread_time()
                for b in block:
                    learner.update(b)
                res["upd_A" if a else "upd_B"].append(time.thread_time() - t0)
            for a in order:
                use(a)
                t0 = time.thread_time()
                run_learning_episode(core, 10_000_100 + r, lb, 0.5, np.random.default_rng(r), None)
                res["ep_A" if a else "ep_B"].append(time.thread_time() - t0)
    finally:
        use(False)
    out = {"reps": reps, "weights_equal": all(torch.equal(x, y) for x, y in
                                              zip(la.net.state_dict().values(), lb.net.state_dict().values()))}
    tot_a = [x + y for x, y in zip(res["upd_A"], res["ep_A"])]
    tot_b = [x + y for x, y in zip(res["upd_B"], res["ep_B"])]
    for k, a_s, b_s in (("updates_24", res["upd_A"], res["upd_B"]), ("episode", res["ep_A"], res["ep_B"]),
                        ("episode_plus_updates", tot_a, tot_b)):
        out[k] = {"A_median": round(statistics.median(a_s), 4), "B_median": round(statistics.median(b_s), 4),
                  "A_min": round(min(a_s), 4), "B_min": round(min(b_s), 4),
                  "ratio_median": round(statistics.median(x / y for x, y in zip(a_s, b_s)), 3)}
    return out


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]) if len(sys.argv) > 1 else 10)), flush=True)
