"""The learner's batched "expected" target (Learner.expected_targets, NumpyQ.expected_q_batch) against the
readable per-item Learner.expected_target_q, bit for bit: random inputs (1 to 300 candidates, masks, ties)
and real replay items; the update's loss against the per-item form of loss_on."""

import numpy as np
import pytest
import torch

from contracts.scenario import load_scenario
from policy.discrete_event import FirefightCore
from policy.encoding import N_ACTION_FEATURES, N_GLOBAL, SERVICED_COLUMN
from policy.qnet import _pairwise_sum
from policy.rollout import run_learning_episode
from policy.sartsa import Features, Learner, ReplayBuffer, TrainConfig


def _bits(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.int64)


def _reference(learner: Learner, feats: list[Features], done: np.ndarray) -> np.ndarray:
    """What loss_on used before the batched form: one expected_target_q per item, 0.0 when done."""
    return np.array([0.0 if d else learner.expected_target_q(f) for f, d in zip(feats, done)], dtype=np.float64)


def _reference_loss(learner: Learner, batch: list) -> torch.Tensor:
    """Learner.loss_on with the per-item expected target (the code before the batched form)."""
    from policy.sartsa import _batch
    x_i = _batch([(b[0], b[1]) for b in batch])
    b_i = torch.tensor([b[2] for b in batch], dtype=torch.float32)
    disc = torch.tensor([0.0 if b[6] else learner.gamma ** b[3] for b in batch], dtype=torch.float32)
    with torch.no_grad():
        q_j = torch.tensor([0.0 if b[6] else learner.expected_target_q(b[4]) for b in batch], dtype=torch.float32)
        y = b_i + disc * q_j
    return torch.mean((learner.net(*x_i) - y) ** 2)


def test_pairwise_sum_is_numpys_add_reduce_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in list(range(1, 300)) + [511, 512, 513, 1000, 1029]:
        a = rng.normal(size=n) * 10.0 ** rng.integers(-8, 8, size=n)  # wide range: the order shows
        assert _bits(0.0 + _pairwise_sum(a, 0, n)) == _bits(np.add.reduce(a)), n
        assert _bits((0.0 + _pairwise_sum(a, 0, n)) / n) == _bits(a.mean()), n
        lo = n // 3  # an offset start
        assert _bits(0.0 + _pairwise_sum(a, lo, n - lo)) == _bits(a[lo:].sum()), n


def _random_features(rng, net, n_cand: int) -> Features:
    n_obs_nz = int(rng.integers(0, 40))
    idx = rng.integers(0, net.n_obs, size=n_obs_nz)
    if n_obs_nz > 2:
        idx[1] = idx[0]  # a repeated input adds
    val = rng.normal(size=n_obs_nz).astype(np.float32)
    g = rng.normal(size=N_GLOBAL).astype(np.float32)
    cells = rng.integers(-1, net.n_act, size=(n_cand, 2)).astype(np.int64)
    cells[0] = -1  # explore: no action row
    f = (rng.normal(size=(n_cand, N_ACTION_FEATURES)) * (rng.random((n_cand, N_ACTION_FEATURES)) < 0.6))
    f = f.astype(np.float32)
    f[:, SERVICED_COLUMN] = rng.random(n_cand) < rng.choice([0.0, 0.3, 0.9])  # some, none or most masked
    if n_cand > 3 and rng.random() < 0.3:  # ties: a candidate repeated
        cells[2], f[2] = cells[1], f[1]
    return Features(idx, val, g, cells, f)


@pytest.mark.parametrize("mask", [False, True])
def test_batched_expected_target_is_the_per_item_one_on_random_inputs(mask):
    learner = Learner(400, 0.999, TrainConfig(target="expected", mask_serviced=mask))
    rng = np.random.default_rng(1 + mask)
    torch.manual_seed(5)
    with torch.no_grad():
        for p in learner.target.parameters():
            p.normal_(0.0, 0.4)  # Q values of order one, and both signs
    checked = 0
    for rep in range(60):
        n = int(rng.integers(1, 70))
        sizes = rng.integers(1, 300 if rep % 4 == 0 else 40, size=n)  # mostly small, sometimes > 128 candidates
        feats = [_random_features(rng, learner.target, int(k)) for k in sizes]
        done = rng.random(n) < 0.1
        for eps in (0.0, 1.0, 0.05, float(rng.random())):
            learner.eps = eps
            got = learner.expected_targets(feats, done)
            assert got.dtype == np.float64 and got.shape == (n,)
            np.testing.assert_array_equal(_bits(got), _bits(_reference(learner, feats, done)))
            checked += n
    assert checked > 4000


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    return sc, FirefightCore(sc)


@pytest.mark.parametrize("mask", [False, True])
def test_batched_expected_target_and_loss_on_real_replay_items(paper, mask):
    sc, core = paper
    cfg = TrainConfig(target="expected", mask_serviced=mask, explore_return=True, credit="team",
                      target_update_interval=3)
    learner = Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, cfg)
    buf = ReplayBuffer(5000, 0)
    for seed in (2, 3):
        run_learning_episode(core, seed, learner, 0.8, np.random.default_rng(seed), buf.add)
    assert any(b[6] for b in buf.data)  # the episode-end items (no bootstrap) are in the buffer
    for u in range(8):  # move the nets apart and through target syncs
        batch = buf.sample(64)
        batch[0] = next(b for b in buf.data if b[6])
        learner.eps = (0.8, 0.05, 0.0, 1.0)[u % 4]
        done = np.array([b[6] for b in batch])
        feats = [b[4] for b in batch]
        np.testing.assert_array_equal(_bits(learner.expected_targets(feats, done)),
                                      _bits(_reference(learner, feats, done)))
        want = _reference_loss(learner, batch)
        got = learner.loss_on(batch)
        assert torch.equal(got, want) and got.requires_grad
        learner.update(batch)
