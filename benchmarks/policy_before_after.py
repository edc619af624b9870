"""Before/after comparison for the policy benchmark: run the SAME script against two source trees.

    PYTHONPATH=<tree> python <this file> [N_PRED N_TRAIN]
    PYTHONPATH=. python benchmarks/policy_before_after.py pieces   (this tree: the prediction path's pieces)

from inside ``<tree>`` (e.g. an old commit unpacked with ``git archive <rev> | tar -x -C DIR``, and
this worktree), interleaved, and compare the printed JSON lines. It uses whatever
``benchmarks.bench_policy`` and ``policy`` the tree has (the old bench's ``_prediction`` returns
fewer columns), so the timings are that tree's code; the hashes (greedy episodes with the shipped
checkpoint; random-action environment episodes with their plan logs, reward logs and world
snapshots; a short ``policy.train`` run's metrics rows without wall times and its weights) must be
equal across trees when a change keeps every result. Times: wall from the bench functions, CPU
(``time.thread_time``) of ``run_learning_episode`` and ``Learner.update`` during the training run.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def _hashes() -> dict:
    from contracts.scenario import load_scenario
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.sartsa import TrainConfig
    from policy.train import train

    sc = load_scenario("paper")
    out = {}
    pol, core, rng, h = load_policy("sartsa", sc), FirefightCore(sc), np.random.default_rng(0), hashlib.sha256()
    for seed in (30_000_000, 30_000_001):
        core.reset(seed)
        while not core.done:
            a = pol.act(core.observation_input(), rng)
            h.update(pol.last_q_values.tobytes() + a.to_bytes(4, "little"))
            core.step(a)
        h.update(repr(core.metrics()).encode())
    out["greedy_episodes"] = h.hexdigest()[:16]
    h = hashlib.sha256()
    for seed in (10_000_000, 10_000_001):
        rng = np.random.default_rng(seed)
        core.reset(seed)
        while not core.done:
            inp = core.observation_input()
            h.update(repr(inp).encode())
            core.step(int(rng.integers(0, len(inp.fires) + 1)))
        h.update(repr((core.metrics(), core.plan_log, core.reward_log, core.reward_scout,
                       core.world.snapshot())).encode())
    out["random_env_episodes"] = h.hexdigest()[:16]
    with tempfile.TemporaryDirectory() as d:
        train(sc, TrainConfig(episodes=4, warmup_transitions=300, eval_every=0), Path(d), quiet=True,
              checkpoint_every=10**9)
        h = hashlib.sha256()
        with open(Path(d) / "metrics.csv") as fh:
            for r in csv.DictReader(fh):
                r.pop("wall_s")
                h.update(repr(sorted(r.items())).encode())
        out["train_rows"] = h.hexdigest()[:16]
        sd = torch.load(Path(d) / "checkpoint.pt", weights_only=True)["state_dict"]
        weights = b"".join(v.numpy().tobytes() for _, v in sorted(sd.items()))
        out["train_weights"] = hashlib.sha256(weights).hexdigest()[:16]
    return out


def main(n_pred: int, n_train: int) -> dict:
    import benchmarks.bench_policy as bp
    import policy.sartsa as ps
    import policy.train as pt
    from contracts.scenario import load_scenario

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    res = bp._prediction(sc, n_pred)
    out = {"pred_wall": statistics.median(res[0]), "episode_wall": statistics.median(res[2]), "decisions": res[-1]}
    acc = {"episode": 0.0, "update": 0.0}
    f_ep, f_up = pt.run_learning_episode, ps.Learner.update

    def episode(*a, **k):
        t0 = time.thread_time()
        try:
            return f_ep(*a, **k)
        finally:
            acc["episode"] += time.thread_time() - t0

    def update(self, batch):
        t0 = time.thread_time()
        try:
            return f_up(self, batch)
        finally:
            acc["update"] += time.thread_time() - t0

    pt.run_learning_episode, ps.Learner.update = episode, update
    try:
        r = bp._training(sc, n_train)
    finally:
        pt.run_learning_episode, ps.Learner.update = f_ep, f_up
    out["train_wall"] = r[0] if isinstance(r, tuple) else r
    out["train_cpu_episode"] = acc["episode"] / n_train
    out["train_cpu_updates"] = acc["update"] / n_train
    out.update(_hashes())
    return out


def pieces() -> str:
    """Per-decision CPU time of the prediction path's pieces (this tree's code only), in a hot loop over
    the recorded decisions of three greedy `paper` episodes (min of 5 passes): ``... pieces``."""
    from contracts.scenario import load_scenario
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.relative import _NO_PLANNER, _encode_v2
    from policy.sartsa import featurize_for

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    pol, core, rng, inps = load_policy("sartsa", sc), FirefightCore(sc), np.random.default_rng(0), []
    for seed in (30_000_000, 30_000_001, 30_000_002):
        core.reset(seed)
        while not core.done:
            inp = core.observation_input()
            inps.append(inp)
            core.step(pol.act(inp, rng))
    enc = pol.net._fast_encoder
    rows = enc.rows  # the encoder's own step: fire, scout and tanker rows -> arrays
    pre = [(*rows(i), i) for i in inps]
    feats = [featurize_for(pol.net, i, pol.team) for i in inps]
    parts = [
        ("`SartsaPolicy.act` (all of the below)", lambda i: pol.act(i, rng), inps),
        ("`featurize_for` (encoder, with the T_UB column)", lambda i: featurize_for(pol.net, i, pol.team), inps),
        (". . fire, scout and tanker rows -> arrays (`np.fromiter`)", rows, inps),
        (". . the compiled kernel `_encode_v2` (maps, features, T_UB of every tanker x fire pair)",
         lambda p: _encode_v2(p[0], p[1], p[2], p[4].agent_index, float(p[4].t_s), float(p[4].explore_progress),
                              enc.fconst, enc.iconst, enc.pconst if p[3] else _NO_PLANNER, p[3]), pre),
        ("compiled Q of all candidates (`NumpyQ.q_all`)",
         lambda f: pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f), feats),
    ]
    lines = [f"{len(inps)} decisions, {np.mean([len(i.fires) for i in inps]):.1f} known fires on average", "",
             "| piece | us per decision |", "|---|---:|"]
    for label, fn, items in parts:
        best = math.inf
        for _ in range(5):
            t0 = time.thread_time()
            for x in items:
                fn(x)
            best = min(best, time.thread_time() - t0)
        lines.append(f"| {label} | {1e6 * best / len(items):.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    if sys.argv[1:2] == ["pieces"]:
        print(pieces())
    else:
        args = [int(x) for x in sys.argv[1:3]] or [6, 24]
        print(json.dumps(main(*args)), flush=True)
