"""ReplayBuffer.sample_batch (the contiguous copy, policy.arena) gives the arrays and the loss of the list-based
stacking it replaced, bit for bit, on real replay items: while the buffer fills, after it wraps, across
compactions of the record pool and after a pickle round trip (what --resume does); the pickled buffer holds
only the items, as before."""

import pickle

import numpy as np
import pytest
import torch

from contracts.scenario import load_scenario
from policy.discrete_event import FirefightCore
from policy.rollout import run_learning_episode
from policy.sartsa import Features, Learner, ReplayBatch, ReplayBuffer, TrainConfig


# ---- the stacking before the contiguous copy (c52bfa3), kept as the reference
def _old_offsets(arrays):
    n = len(arrays)
    offs = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.fromiter(map(len, arrays), dtype=np.int64, count=n), out=offs[1:])
    return offs


def _old_batch(pairs: list[tuple[Features, int]]):
    n = len(pairs)
    feats = [p for p, _ in pairs]
    idx = [p.obs_index for p in feats]
    return (np.concatenate(idx), _old_offsets(idx)[:-1], np.concatenate([p.obs_value for p in feats]),
            np.concatenate([p.g for p in feats]).reshape(n, -1),
            np.concatenate([p.cells[a] for p, a in pairs]).astype(np.int64, copy=False).reshape(n, -1),
            np.concatenate([p.f[a] for p, a in pairs]).reshape(n, -1))


def _old_stack_all(feats: list[Features]):
    idx = [p.obs_index for p in feats]
    f = [p.f for p in feats]
    return (np.concatenate(idx), _old_offsets(idx), np.concatenate([p.obs_value for p in feats]),
            np.concatenate([p.g for p in feats]).reshape(len(feats), -1), np.concatenate([p.cells for p in feats]),
            np.concatenate(f), _old_offsets(f))


def _old_loss_on(self, batch: list) -> torch.Tensor:
    n = len(batch)
    x_i = [torch.from_numpy(x) for x in _old_batch([(b[0], b[1]) for b in batch])]
    b_i = torch.from_numpy(np.fromiter((b[2] for b in batch), dtype=np.float32, count=n))
    disc = torch.from_numpy(np.fromiter((0.0 if b[6] else self.gamma ** b[3] for b in batch), dtype=np.float32,
                                        count=n))
    with torch.no_grad():
        if self.cfg.target == "expected":
            done = np.fromiter((b[6] for b in batch), dtype=bool, count=n)
            q_j = torch.from_numpy(self.expected_targets([b[4] for b in batch], done).astype(np.float32))
        else:
            q_j = self.target(*[torch.from_numpy(x) for x in _old_batch([(b[4], b[5]) for b in batch])])
        y = b_i + disc * q_j
    return torch.mean((self.net(*x_i) - y) ** 2)


def _same(a, b) -> bool:
    """Same dtype, shape, layout and bytes."""
    a, b = np.asarray(a), np.asarray(b)
    return (a.dtype == b.dtype and a.shape == b.shape and a.flags.c_contiguous == b.flags.c_contiguous
            and a.tobytes() == b.tobytes())


def _check(rb: ReplayBatch, items: list) -> None:
    assert all(_same(x, y) for x, y in zip(rb.x_i, _old_batch([(b[0], b[1]) for b in items])))
    assert len(rb.x_i) == 6 and len(rb.next_all) == 7
    assert all(_same(x, y) for x, y in zip(rb.next_all, _old_stack_all([b[4] for b in items])))
    assert all(_same(x, y) for x, y in zip(rb.next_chosen(), _old_batch([(b[4], b[5]) for b in items])))
    assert _same(rb.b_i, np.array([b[2] for b in items], dtype=np.float32))
    assert [(type(t), t) for t in rb.dt] == [(type(b[3]), b[3]) for b in items]
    assert rb.done.tolist() == [b[6] for b in items] and rb.a_j.tolist() == [b[5] for b in items]


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    return sc, FirefightCore(sc)


@pytest.mark.parametrize("target", ["expected", "sarsa"])
def test_sample_batch_is_the_old_stacking_and_loss_bit_for_bit(paper, target):
    sc, core = paper
    cfg = TrainConfig(target=target, mask_serviced=target == "expected", explore_return=True, credit="team",
                      target_update_interval=5)
    learner = Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, cfg)
    # capacity 900: the ring wraps in the second episode; the record pool is compacted several times
    buf, twin = ReplayBuffer(900, 0), ReplayBuffer(900, 0)
    checked = 0
    for seed in (2, 3, 4):
        items = []
        run_learning_episode(core, seed, learner, 0.8, np.random.default_rng(seed), items.append)
        for it in items:
            buf.add(it)
            twin.add(it)
        if seed == 3:
            buf = pickle.loads(pickle.dumps(buf))  # what train_state.pt does; the copy is rebuilt on first use
        for u in range(6):
            items = twin.sample(64)  # the same draw
            rb = buf.sample_batch(64)
            _check(rb, items)
            learner.eps = (0.8, 0.05, 0.0, 1.0)[u % 4]
            want = _old_loss_on(learner, items)
            got = learner.loss_on(rb)
            assert torch.equal(got, want) and got.requires_grad
            assert torch.equal(learner.loss_on(items), want)  # the list path gives the same
            learner.update(rb)
            checked += 1
    assert len(buf) == 900 and any(b[6] for b in buf.data) and checked == 18
    assert buf.rng.bit_generator.state == twin.rng.bit_generator.state


def test_pickled_buffer_holds_only_the_items(paper):
    sc, core = paper
    learner = Learner(sc.map.width_cells * sc.map.height_cells, core.gamma, TrainConfig())
    buf = ReplayBuffer(5000, 0)
    run_learning_episode(core, 5, learner, 1.0, np.random.default_rng(1), buf.add)
    buf.sample_batch(8)  # builds the contiguous copy
    state = buf.__getstate__()
    assert sorted(state) == ["capacity", "data", "pos", "rng"]
    again = pickle.loads(pickle.dumps(buf))
    slots = np.arange(len(buf))
    _check(again.batch(slots), [buf.data[k] for k in slots])
