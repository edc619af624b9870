"""policy.optim.RowSparseAdam against torch.optim.SparseAdam: same weights and state, bit for bit."""

import pytest
import torch
from torch import nn

from policy.optim import RowSparseAdam


def _tables(seed: int):
    torch.manual_seed(seed)
    bag = nn.EmbeddingBag(300, 16, mode="sum", sparse=True)
    emb = nn.Embedding(41, 16, padding_idx=40, sparse=True)
    return bag, emb


def _run(opt_cls, steps: int, lr: float, maximize: bool = False):
    bag, emb = _tables(0)
    opt = opt_cls([bag.weight, emb.weight], lr=lr, maximize=maximize)
    g = torch.Generator().manual_seed(1)
    for t in range(steps):
        n = 1 + t % 7  # bags per batch
        lens = torch.randint(0, 12, (n,), generator=g)  # empty bags too
        idx = torch.randint(0, 30 + 20 * t, (int(lens.sum()),), generator=g) % 300  # repeated rows, old and new
        offs = torch.cat([torch.zeros(1, dtype=torch.long), torch.cumsum(lens, 0)[:-1]])
        w = torch.rand(len(idx), generator=g) * 3.0
        cells = torch.randint(0, 41, (n, 2), generator=g)  # row 40 = padding: no gradient
        y = torch.randn(n, generator=g)
        out = (bag(idx, offs, per_sample_weights=w) + emb(cells).sum(1)).pow(2).sum(1)
        loss = ((out - y) ** 2).mean() * (1e-4 if t % 5 == 0 else 1.0)  # tiny gradients too
        opt.zero_grad()
        loss.backward()
        if t == 3:
            emb.weight.grad = None  # a table without gradient this step
        opt.step()
    return bag, emb, opt


@pytest.mark.parametrize("maximize", [False, True])
def test_row_sparse_adam_is_sparse_adam_bit_for_bit(maximize):
    ref = _run(torch.optim.SparseAdam, 60, 1e-2, maximize)
    new = _run(RowSparseAdam, 60, 1e-2, maximize)
    for a, b in zip(ref[:2], new[:2]):
        assert torch.equal(a.weight, b.weight)
    sa, sb = ref[2].state_dict(), new[2].state_dict()
    assert sa["param_groups"] == sb["param_groups"]
    for k in sa["state"]:
        assert sa["state"][k]["step"] == sb["state"][k]["step"]
        assert torch.equal(sa["state"][k]["exp_avg"], sb["state"][k]["exp_avg"])
        assert torch.equal(sa["state"][k]["exp_avg_sq"], sb["state"][k]["exp_avg_sq"])
    assert not torch.equal(ref[0].weight, _tables(0)[0].weight)  # the run did move the weights


def test_row_sparse_adam_state_dict_loads_into_sparse_adam():
    """A training state written with RowSparseAdam resumes with either optimiser (same state dict)."""
    bag, emb, opt = _run(RowSparseAdam, 5, 1e-3)
    other = torch.optim.SparseAdam([bag.weight, emb.weight], lr=1e-3)
    other.load_state_dict(opt.state_dict())
    back = RowSparseAdam([bag.weight, emb.weight], lr=1e-3)
    back.load_state_dict(other.state_dict())
    assert back.state_dict()["state"][0]["step"] == 5


def test_row_sparse_adam_rejects_dense_gradients():
    w = nn.Parameter(torch.zeros(3, 2))
    opt = RowSparseAdam([w])
    w.grad = torch.ones(3, 2)
    with pytest.raises(RuntimeError, match="dense gradients"):
        opt.step()
