"""Policy benchmark: prediction and training seconds per episode on `paper`, factored vs dense Q.

Prediction = time inside ``Policy.act`` per episode (encoding the observation + evaluating all
l + 1 candidates), with the Q evaluation alone also shown; training = wall time per episode of
``policy.train`` (environment, epsilon-greedy acting, replay updates). The paper's published
times (Table II, 1x1 FOV) are 0.187 s (prediction) and 1.78 s (training) per episode.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

PAPER_PRED_S, PAPER_TRAIN_S = 0.187, 1.7816


def _prediction(sc, n: int) -> tuple[list[float], list[float], list[float], int]:
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.sartsa import featurize_for, featurize_reference

    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)
    per_ep, q_only, walls, ref_ep, decisions = [], [], [], [], 0
    for k in range(n):
        core.reset(30_000_000 + k)
        t_act = t_q = t_ref = 0.0
        w0 = time.perf_counter()
        while not core.done:
            inp = core.observation_input()
            t0 = time.perf_counter()
            f = featurize_for(pol.net, inp, pol.team)
            t1 = time.perf_counter()
            q = pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)
            a = int(np.argmax(q))
            t2 = time.perf_counter()
            # baseline in the same run, same decision: the readable encoders + numpy Q
            r = featurize_reference(inp, pol.team, pol.net.pool_cells)
            pol._q.q_all_numpy(r.obs_index, r.obs_value, r.g, r.cells, r.f)
            t3 = time.perf_counter()
            t_act += t2 - t0
            t_q += t2 - t1
            t_ref += t3 - t2
            core.step(a)
            decisions += 1
        walls.append(time.perf_counter() - w0 - t_ref)
        per_ep.append(t_act)
        q_only.append(t_q)
        ref_ep.append(t_ref)
    return per_ep, q_only, walls, ref_ep, decisions // n


def _training(sc, n: int) -> float:
    from policy.sartsa import TrainConfig
    from policy.train import train

    with tempfile.TemporaryDirectory() as d:
        cfg = TrainConfig(episodes=n, warmup_transitions=500, eval_every=0)
        summary = train(sc, cfg, Path(d), quiet=True, checkpoint_every=10**9)
    return summary["train_s_per_episode"]


def _factored_vs_dense(sc, reps: int) -> tuple[float, float, float, int]:
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.qnet import dense_first_layer, dense_forward, dense_input_rows
    from policy.sartsa import featurize_for

    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)
    core.reset(30_000_100)
    while len(core.tracks) < 20 and not core.done:  # a mid-episode decision with many known fires
        core.step(0)
    f = featurize_for(pol.net, core.observation_input(), pol.team)
    net = pol.net
    x = torch.from_numpy(np.stack([dense_input_rows(net.n_obs, net.n_act, f.obs_index, f.obs_value, f.g, c, f.f[k])
                                   for k, c in enumerate(f.cells)]))
    args = [torch.from_numpy(a) for a in (f.obs_index, f.obs_value, f.g, f.cells, f.f)]

    def med(fn):
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts)

    with torch.no_grad():
        w1 = dense_first_layer(net).contiguous()  # assembled once: time only the forward itself
        dense = med(lambda: dense_forward(net, x, w1))
        fact_t = med(lambda: net.q_all(*args))
        same = torch.allclose(dense_forward(net, x), net.q_all(*args), atol=1e-5)
    fact_np = med(lambda: pol._q.q_all_numpy(f.obs_index, f.obs_value, f.g, f.cells, f.f))
    fact_jit = med(lambda: pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f))
    assert same, "factored and dense Q differ"
    return dense, fact_t, fact_np, fact_jit, len(f.cells), x.shape[1], net.encoder


def run(quick: bool = False) -> str:
    from contracts.scenario import load_scenario

    torch.set_num_threads(1)
    sc = load_scenario("paper")
    n_pred, n_train, reps = (3, 8, 5) if quick else (20, 60, 30)
    per_ep, q_only, walls, ref_ep, dec = _prediction(sc, n_pred)
    train_s = _training(sc, n_train)
    dense, fact_t, fact_np, fact_jit, n_cand, width, encoder = _factored_vs_dense(sc, reps)
    p_med, q_med, w_med = statistics.median(per_ep), statistics.median(q_only), statistics.median(walls)
    r_med = statistics.median(ref_ep)
    lines = [
        "## policy",
        "",
        "`python -m benchmarks policy` (5 agents = 3 scouts + 2 tankers, 30 fires, 100 x 100 cells, "
        f"~{dec} decisions per episode; medians over {n_pred} prediction episodes, training = mean over "
        f"{n_train} episodes of `policy.train` after a 500-transition warm-up; 1 torch thread).",
        "",
        "| quantity | ours [s/episode] | paper [s/episode] | paper / ours | goal |",
        "|---|---|---|---|---|",
        f"| prediction (encode + all-candidate Q, inside `Policy.act`) | {p_med:.4f} | {PAPER_PRED_S} "
        f"| {PAPER_PRED_S / p_med:.1f}x | <= 0.02 |",
        f"| prediction, Q evaluation only | {q_med:.4f} | {PAPER_PRED_S} | {PAPER_PRED_S / q_med:.1f}x | <= 0.02 |",
        f"| prediction with the readable encoders + numpy Q (baseline, same decisions) | {r_med:.4f} | {PAPER_PRED_S} "
        f"| {PAPER_PRED_S / r_med:.1f}x | - |",
        f"| training (env + acting + {24} replay updates) | {train_s:.3f} | {PAPER_TRAIN_S} "
        f"| {PAPER_TRAIN_S / train_s:.1f}x | <= 0.2 |",
        f"| whole greedy episode wall time (env + policy) | {w_med:.3f} | - | - | - |",
        "",
        f"Q evaluation of all {n_cand} candidates of one decision, same weights (median of {reps}):",
        "",
        "| method | time [ms] | dense / method |",
        "|---|---|---|",
        f"| dense forward, torch ({width}-wide input per candidate, encoder {encoder}, W assembled once) "
        f"| {1e3 * dense:.3f} | 1.0x |",
        f"| factored, torch (`FactoredQNet.q_all`) | {1e3 * fact_t:.3f} | {dense / fact_t:.1f}x |",
        f"| factored, numpy (`NumpyQ.q_all_numpy`) | {1e3 * fact_np:.3f} | {dense / fact_np:.1f}x |",
        f"| factored, compiled loops (`NumpyQ.q_all`, numba; used for acting) | {1e3 * fact_jit:.3f} "
        f"| {dense / fact_jit:.1f}x |",
        "",
        "Prediction encodes with the compiled `policy.relative.FastEncoderV2` (bit-equal to the readable "
        f"per-part encoders, tested): {r_med / p_med:.1f}x faster than the readable path on the same decisions "
        f"({1e6 * p_med / dec:.0f} vs {1e6 * r_med / dec:.0f} us per decision).",
    ]
    return "\n".join(lines)
