"""MA-SARTSA: reward buffers B_i (Eq. 8/9) against a brute-force recomputation; training smoke test."""

import math

import numpy as np
import torch

from policy.api import load_policy
from policy.core import FirefightCore
from policy.rollout import run_learning_episode
from policy.sartsa import REWARD_SCALE, Learner, ReplayBuffer, TrainConfig
from policy.train import train
from sitl.scenario import load_scenario


class _Spy(FirefightCore):
    """Records every decision (agent, time) so the test can rebuild each scout's timeline."""

    def step(self, action):
        self.decisions.append((self.current, self.t))
        super().step(action)

    def reset(self, seed):
        self.decisions = []
        super().reset(seed)


def test_reward_buffers_and_time_gaps_match_a_brute_force_timeline():
    sc = load_scenario("paper")
    core = _Spy(sc)
    learner = Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, TrainConfig())
    stored = []
    run_learning_episode(core, 77, learner, 0.7, np.random.default_rng(0), stored.append)
    log, g = core.reward_log, core.gamma
    assert len(log) > 5
    want = []
    for i in range(core.n_scouts):
        ts = [t for a, t in core.decisions if a == i] + [core.t]
        for k, (t_i, t_j) in enumerate(zip(ts, ts[1:])):
            b = sum(g ** (tk - t_i) * r * REWARD_SCALE for tk, r in log if t_i < tk <= t_j)
            want.append((round(t_i, 6), b, t_j - t_i, k == len(ts) - 2))
    got = []
    open_t = {}
    for a, t in core.decisions:
        open_t.setdefault(a, []).append(t)
    # stored items are in completion order; match them by (start time) instead
    starts = sorted((round(t, 6), a) for a, t in core.decisions)
    assert len(stored) == len(starts) == len(want)
    by_start = {w[0]: w for w in want}
    for item in stored:
        dt, b, done = item[3], item[2], item[6]
        matches = [w for w in want if math.isclose(w[2], dt, abs_tol=1e-9) and math.isclose(w[1], b, abs_tol=1e-12)
                   and w[3] == done]
        got.append(bool(matches))
    assert all(got) and len(by_start) > 10


def test_loss_is_finite_and_falls_on_a_fixed_batch():
    sc = load_scenario("paper")
    core = FirefightCore(sc)
    cfg = TrainConfig(target_update_interval=10_000)
    learner = Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, cfg)
    buf = ReplayBuffer(5000, 0)
    run_learning_episode(core, 5, learner, 1.0, np.random.default_rng(1), buf.add)
    batch = buf.sample(64)
    losses = [learner.update(batch) for _ in range(60)]
    assert all(math.isfinite(x) for x in losses)
    assert losses[-1] < 0.5 * losses[0]


def test_training_smoke_writes_a_loadable_checkpoint(tmp_path):
    sc = load_scenario("test")
    cfg = TrainConfig(episodes=4, warmup_transitions=5, updates_per_episode=3, eval_every=2)
    summary = train(sc, cfg, tmp_path, quiet=True, checkpoint_every=2)
    assert summary["episodes_done"] == 4
    for name in ("checkpoint.pt", "metrics.csv", "learning_curve.png", "config.json"):
        assert (tmp_path / name).is_file()
    pol = load_policy(str(tmp_path / "checkpoint.pt"), sc)
    assert pol.meta["train_config"]["episodes"] == 4 and pol.meta["scenario"]["name"] == "test"
    core = FirefightCore(sc)
    core.reset(3)
    inp = core.observation_input()
    q = pol.q_values(inp)
    assert q.shape == (1 + len(inp.fires),) and np.all(np.isfinite(q))
    assert pol.act(inp, np.random.default_rng(0)) == int(np.argmax(q))
    torch.set_num_threads(2)
