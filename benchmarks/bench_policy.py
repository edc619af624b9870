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


def _numpy_tub_features(enc, inp, explore_return: bool = False):
    """The encoder as it was before the T_UB column was compiled (baseline): the kernel's point-mass
    column, then the planner's bound from the readable ``policy.durations.planner_service_bounds``."""
    import itertools

    from policy.durations import planner_service_bounds
    from policy.encoding import _FIRE_COLS, _GET
    from policy.relative import _NO_PLANNER, _TK_GET_NO_POSE, _encode_v2

    n, k = len(inp.fires), len(_FIRE_COLS)
    a = np.fromiter(itertools.chain.from_iterable(map(_GET, inp.fires)), float, k * n).reshape(n, k)
    sc = np.array(inp.scouts_e_n, dtype=float).reshape(-1, 2)
    tk = np.array([_TK_GET_NO_POSE(t) for t in inp.tankers], dtype=float).reshape(-1, 6)
    *out, _ = _encode_v2(a, sc, tk, inp.agent_index, float(inp.t_s), float(inp.explore_progress), enc.fconst,
                         enc.iconst, _NO_PLANNER, False)
    if n and inp.tankers:
        pe, pn = inp.scouts_e_n[inp.agent_index]
        travel = np.hypot(a[:, 0] - pe, a[:, 1] - pn) / enc.team.scout_speed_m_s
        ready = float(inp.t_s) + travel + enc.team.observe_time_s
        serv = planner_service_bounds(inp.tankers, a[:, 0], a[:, 1], a[:, 5], a[:, 6], ready, enc.team)
        out[4][1:, 7] = (np.minimum(serv, 3600.0) / 100.0).astype(np.float32)
    if explore_return:
        from policy.encoding import set_explore_return

        set_explore_return(out[4], inp)
    return out


def _prediction(sc, n: int):
    """``Policy.act`` of the shipped checkpoint as the mission calls it (its explore-return feature and
    serviced-fire mask included), and on the same decisions the Q evaluation alone and two baselines."""
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.encoding import allowed_options
    from policy.sartsa import featurize_reference, greedy_action

    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)
    rng = np.random.default_rng(0)  # unused by a greedy policy; the API takes one
    per_ep, q_only, walls, ref_ep, old_ep, cpu_ep, decisions = [], [], [], [], [], [], 0
    for k in range(n):
        core.reset(30_000_000 + k)
        t_act = t_q = t_ref = t_old = c_act = 0.0
        w0 = time.perf_counter()
        while not core.done:
            inp = core.observation_input()
            c0 = time.thread_time()
            t0 = time.perf_counter()
            a = pol.act(inp, rng)
            t1 = time.perf_counter()
            c_act += time.thread_time() - c0
            f = pol._last_features
            t1q = time.perf_counter()
            q = pol._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)
            t2 = time.perf_counter()
            # baselines in the same run, same decision: the readable encoders + numpy Q; and the
            # encoder with the readable (numpy) T_UB column, as before it was compiled
            r = featurize_reference(inp, pol.team, pol.net.pool_cells, pol.explore_return)
            pol._q.q_all_numpy(r.obs_index, r.obs_value, r.g, r.cells, r.f)
            greedy_action(q, allowed_options(r.f, pol.mask_serviced))
            t3 = time.perf_counter()
            o = _numpy_tub_features(pol.net._fast_encoder, inp, pol.explore_return)
            qo = pol._q.q_all(*o)
            ao = greedy_action(qo, allowed_options(o[4], pol.mask_serviced))
            t4 = time.perf_counter()
            assert np.array_equal(o[4], f.f) and np.array_equal(qo, q) and ao == a, "compiled T_UB column differs"
            t_act += t1 - t0
            t_q += t2 - t1q
            t_ref += t3 - t2
            t_old += t4 - t3
            core.step(a)
            decisions += 1
        walls.append(time.perf_counter() - w0 - (t_ref + t_old + t_q))
        per_ep.append(t_act)
        q_only.append(t_q)
        ref_ep.append(t_ref)
        old_ep.append(t_old)
        cpu_ep.append(c_act)
    return per_ep, q_only, walls, ref_ep, old_ep, cpu_ep, decisions // n


#: Inside ``Policy.act``, by part (wrapped with a thread-time clock in a separate pass; module-level
#: names, so the wrapper is what ``act`` calls): (label, module, class or None, attribute).
_ACT_PARTS = (
    ("fire / scout / tanker rows from the observation (`FastEncoderV2.rows`)", "policy.relative", "FastEncoderV2",
     "rows"),
    ("encoder kernel + explore-return feature + Q of all candidates + masked argmax, one compiled call "
     "(`policy.api._act_kernel`, numba)", "policy.api", None, "_act_kernel"),
    # the parts below run only where act falls back to q_values (the planner bound's heading search)
    ("encoder kernel incl. the T_UB column (`_encode_v2`, numba)", "policy.relative", None, "_encode_v2"),
    ("explore-return feature (`set_explore_return`)", "policy.sartsa", None, "set_explore_return"),
    ("Q of all candidates (`NumpyQ.q_all`, numba)", "policy.qnet", "NumpyQ", "q_all"),
    ("serviced-fire mask (`allowed_options`)", "policy.api", None, "allowed_options"),
    ("masked argmax (`greedy_action`)", "policy.api", None, "greedy_action"),
)


def _act_profile(sc, n: int):
    """Thread time per part of ``Policy.act`` over ``n`` episodes (other seeds than the timing pass)."""
    from policy.api import load_policy
    from policy.discrete_event import FirefightCore
    from policy.rollout import run_policy_episode

    pol = load_policy("sartsa", sc)
    core = FirefightCore(sc)
    rng = np.random.default_rng(0)
    with _Parts(_ACT_PARTS) as parts:
        total = sum(run_policy_episode(core, 30_000_500 + k, pol, rng, clock=time.thread_time)[1] for k in range(n))
    decisions = parts.calls[_ACT_PARTS[0][0]]  # the rows are built once per decision
    return total / n, parts, decisions / n


def shipped_train_config(sc):
    """The learner settings of the scenario's shipped checkpoint (what `policy.train` was run with)."""
    from policy.api import shipped_checkpoint
    from policy.evaluate import learner_like

    return learner_like(str(shipped_checkpoint(sc)))


def _training(sc, n: int, base=None) -> float:
    """Mean wall seconds per episode of ``policy.train`` with ``base``'s learner settings (default:
    ``TrainConfig()``), ``n`` episodes after a 500-transition warm-up; and the CPU time by part."""
    import dataclasses

    from policy.sartsa import TrainConfig
    from policy.train import train

    with tempfile.TemporaryDirectory() as d, _Parts(_PARTS) as parts:
        cfg = dataclasses.replace(base or TrainConfig(), episodes=n, warmup_transitions=500, eval_every=0)
        summary = train(sc, cfg, Path(d), quiet=True, checkpoint_every=10**9)
    return summary["train_s_per_episode"], parts, cfg


#: What the training time is split into: (depth, label, module, class or None, attribute). A part's
#: time includes the deeper parts listed under it.
_PARTS = (
    (0, "episode: environment + acting (`run_learning_episode`)", "policy.train", None, "run_learning_episode"),
    (1, "environment steps (`FirefightCore.step`)", "policy.discrete_event", "FirefightCore", "step"),
    (2, "tanker hand-over: planner (`policy.dispatch.dispatch` -> `planner.allocate`)", "policy.discrete_event", None,
     "dispatch"),
    (2, "explore (`_start_explore`: sweep, FOV test, detection draws)", "policy.discrete_event", "FirefightCore",
     "_start_explore"),
    (2, "observations (`_observe`)", "policy.discrete_event", "FirefightCore", "_observe"),
    (2, "world advance (`_advance_world`)", "policy.discrete_event", "FirefightCore", "_advance_world"),
    (2, "retardant drops (`_do_drop`)", "policy.discrete_event", "FirefightCore", "_do_drop"),
    (1, "observation rows (`FirefightCore.observation_input`)", "policy.discrete_event", "FirefightCore",
     "observation_input"),
    (1, "encoding incl. the T_UB column (`Learner.featurize`)", "policy.sartsa", "Learner", "featurize"),
    (1, "Q of all candidates (`Learner.q_all`)", "policy.sartsa", "Learner", "q_all"),
    (0, "replay updates (`Learner.update`)", "policy.sartsa", "Learner", "update"),
)


class _Parts:
    """Thread (CPU) time per part, by wrapping the functions (restored on exit). ``parts``: rows of
    ``(..., label, module, class or None, attribute)``. Each wrapped call also costs the wrapper's
    own clock reads: :meth:`overhead_s` measures that, and :meth:`net_s` takes it off."""

    def __init__(self, parts):
        self.parts = parts
        self.acc, self.calls = {}, {}

    def _wrap(self, fn, label):
        self.acc.setdefault(label, 0.0)
        self.calls.setdefault(label, 0)

        def timed(*a, **k):
            t0 = time.thread_time()
            try:
                return fn(*a, **k)
            finally:
                self.acc[label] += time.thread_time() - t0
                self.calls[label] += 1

        return timed

    def __enter__(self):
        import importlib

        self._undo = []
        for *_, label, mod, cls, attr in self.parts:
            owner = getattr(importlib.import_module(mod), cls) if cls else importlib.import_module(mod)
            fn = getattr(owner, attr)
            setattr(owner, attr, self._wrap(fn, label))
            self._undo.append((owner, attr, fn))
        return self

    def __exit__(self, *exc):
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)
        return False

    @staticmethod
    def overhead_s(n: int = 20_000) -> float:
        """Thread time the wrapper adds to one call: a wrapped no-op minus the bare one (median of 5)."""
        def noop():
            return None

        runs = []
        for _ in range(5):
            timed = _Parts(())._wrap(noop, "noop")
            c0 = time.thread_time()
            for _ in range(n):
                noop()
            c1 = time.thread_time()
            for _ in range(n):
                timed()
            c2 = time.thread_time()
            runs.append(((c2 - c1) - (c1 - c0)) / n)
        return statistics.median(runs)

    def net_s(self, label: str, overhead_s: float) -> float:
        """A part's time without its wrappers' own cost (the part's own and its nested parts')."""
        return max(self.acc[label] - overhead_s * self.calls[label], 0.0)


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
    per_ep, q_only, walls, ref_ep, old_ep, cpu_ep, dec = _prediction(sc, n_pred)
    n_prof = max(n_pred // 4, 2)
    act_cpu, act_parts, act_dec = _act_profile(sc, n_prof)
    shipped = shipped_train_config(sc)
    # default learner first, then the shipped one, then the default again: the two defaults bracket the
    # shipped run, so a change of the machine's load during the runs shows as a spread between them
    train_a, _, _ = _training(sc, n_train)
    train_ship, parts, cfg_ship = _training(sc, n_train, shipped)
    train_b, _, cfg_def = _training(sc, n_train)
    train_s = (train_a + train_b) / 2
    n_dec = max(parts.calls[_PARTS[1][1]], 1)  # FirefightCore.step calls = decisions
    train_cpu = (parts.acc[_PARTS[0][1]] + parts.acc[_PARTS[-1][1]]) / n_train
    dense, fact_t, fact_np, fact_jit, n_cand, width, encoder = _factored_vs_dense(sc, reps)
    p_med, q_med, w_med = statistics.median(per_ep), statistics.median(q_only), statistics.median(walls)
    r_med, o_med, c_med = statistics.median(ref_ep), statistics.median(old_ep), statistics.median(cpu_ep)
    opts = ", ".join(k for k in ("mask_serviced", "explore_return") if getattr(cfg_ship, k)) or "no options"
    ship_desc = (f"{cfg_ship.credit} credit, {cfg_ship.updates_per_episode} replay updates, target "
                 f"{cfg_ship.target}, {opts}")
    ovh = _Parts.overhead_s()
    parts_sum = sum(act_parts.net_s(lab, ovh) for lab, *_ in _ACT_PARTS) / n_prof
    act_net = act_cpu - ovh * sum(act_parts.calls.values()) / n_prof  # act without the wrappers' cost
    lines = [
        "## policy",
        "",
        "`python -m benchmarks policy` (5 agents = 3 scouts + 2 tankers, 30 fires, 100 x 100 cells, "
        f"~{dec} decisions per episode; the shipped `sartsa_paper.pt` ({ship_desc}); medians over {n_pred} "
        f"prediction episodes, training = mean over {n_train} episodes of `policy.train` after a 500-transition "
        "warm-up; 1 torch thread).",
        "",
        "| quantity | ours [s/episode] | paper [s/episode] | paper / ours | goal |",
        "|---|---|---|---|---|",
        f"| prediction (`Policy.act` as the mission calls it: encode, all-candidate Q, mask) | {p_med:.4f} "
        f"| {PAPER_PRED_S} | {PAPER_PRED_S / p_med:.1f}x | <= 0.02 |",
        f"| prediction, Q evaluation only | {q_med:.4f} | {PAPER_PRED_S} | {PAPER_PRED_S / q_med:.1f}x | <= 0.02 |",
        f"| prediction, CPU time of this process (thread time; the machine's load inflates wall time) | {c_med:.4f} "
        f"| {PAPER_PRED_S} | {PAPER_PRED_S / c_med:.1f}x | <= 0.02 |",
        f"| prediction with the T_UB column from numpy `planner_service_bounds` (baseline: the code before it "
        f"was compiled; same decisions, same results) | {o_med:.4f} | {PAPER_PRED_S} "
        f"| {PAPER_PRED_S / o_med:.1f}x | - |",
        f"| prediction with the readable encoders + numpy Q (baseline, same decisions) | {r_med:.4f} | {PAPER_PRED_S} "
        f"| {PAPER_PRED_S / r_med:.1f}x | - |",
        f"| training as the shipped checkpoint was trained (env + acting + {cfg_ship.updates_per_episode} replay "
        f"updates, its options) | {train_ship:.3f} | {PAPER_TRAIN_S} | {PAPER_TRAIN_S / train_ship:.1f}x | <= 0.2 |",
        f"| training, CPU time of that run (episodes + updates, below) | {train_cpu:.3f} "
        f"| {PAPER_TRAIN_S} | {PAPER_TRAIN_S / train_cpu:.1f}x | <= 0.2 |",
        f"| training with `TrainConfig()`'s learner ({cfg_def.updates_per_episode} updates, no options; mean of a "
        f"run before and after the above: {train_a:.3f}, {train_b:.3f}) | {train_s:.3f} | {PAPER_TRAIN_S} "
        f"| {PAPER_TRAIN_S / train_s:.1f}x | - |",
        f"| whole greedy episode wall time (env + policy) | {w_med:.3f} | - | - | - |",
        "",
        f"Where the prediction time goes (CPU time inside `Policy.act`, {n_prof} other episodes, "
        f"~{act_dec:.0f} decisions each; each part timed by a wrapper, whose own cost, {1e9 * ovh:.0f} ns a call, is "
        f"taken off: the parts sum to {parts_sum:.4f} of {act_net:.4f} s/episode, the rest is `act`'s own Python):",
        "",
        "| part of `Policy.act` | CPU s/episode | us per decision | share |",
        "|---|---:|---:|---:|",
        *(f"| {lab} | {act_parts.net_s(lab, ovh) / n_prof:.4f} "
          f"| {1e6 * act_parts.net_s(lab, ovh) / (act_dec * n_prof):.1f} "
          f"| {act_parts.net_s(lab, ovh) / n_prof / act_net:.0%} |" for lab, *_ in _ACT_PARTS),
        f"| `act`'s own Python (the map check, the compiled call's arguments and results) "
        f"| {(act_net - parts_sum):.4f} | {1e6 * (act_net - parts_sum) / act_dec:.1f} "
        f"| {(act_net - parts_sum) / act_net:.0%} |",
        "",
        f"Where the training time goes (CPU time of the shipped-learner training run over its {n_train} episodes, "
        "by part; the parts marked `. .` are inside the one above them):",
        "",
        "| part | CPU s/episode | us per decision | calls per episode |",
        "|---|---:|---:|---:|",
        *(f"| {'. . ' * depth}{lab} | {parts.acc[lab] / n_train:.4f} | {1e6 * parts.acc[lab] / n_dec:.0f} "
          f"| {parts.calls[lab] / n_train:.0f} |" for depth, lab, *_ in _PARTS),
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
        "Prediction encodes with the compiled `policy.relative.FastEncoderV2`, whose kernel also computes the "
        "planner's T_UB column (`policy.durations.planner_bound_nb`; bit-equal to the readable per-part encoders "
        f"and to `planner_service_bounds`, tested): {o_med / p_med:.1f}x faster than with the numpy T_UB column and "
        f"{r_med / p_med:.1f}x faster than the readable path, on the same decisions ({1e6 * p_med / dec:.0f} vs "
        f"{1e6 * o_med / dec:.0f} vs {1e6 * r_med / dec:.0f} us per decision).",
    ]
    return "\n".join(lines)
