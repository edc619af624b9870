"""The factored all-candidates Q evaluation equals the plain dense forward of the same weights."""

import numpy as np
import torch

from policy.encoding import K_MAPS, N_ACTION_FEATURES, N_GLOBAL
from policy.qnet import FactoredQNet, NumpyQ, dense_forward, dense_input_rows

N_CELLS = 12 * 9
N_OBS, N_ACT = 300, 40  # observation inputs and action rows (row N_ACT: the fixed zero row of explore)


def _net():
    torch.manual_seed(0)
    net = FactoredQNet(N_CELLS, K_MAPS, N_GLOBAL, N_ACTION_FEATURES, 128, 32, n_obs_inputs=N_OBS,
                       n_action_rows=N_ACT, pool_cells=3)
    with torch.no_grad():  # make every part matter
        for p in net.parameters():
            p.add_(0.1 * torch.randn_like(p))
        net.act.weight[N_ACT].zero_()
    return net


def _decision(rng, n_fires=7):
    idx = rng.integers(0, N_OBS, 20)
    idx[5] = idx[3]  # a repeated cell must add up
    val = rng.normal(size=20).astype(np.float32)
    g = rng.normal(size=N_GLOBAL).astype(np.float32)
    cells = np.concatenate([[[-1, -1]], rng.integers(0, N_ACT, (n_fires, 2))]).astype(np.int64)
    f = rng.normal(size=(n_fires + 1, N_ACTION_FEATURES)).astype(np.float32)
    return idx, val, g, cells, f


def dense_input(idx, val, g, rows, f):
    return dense_input_rows(N_OBS, N_ACT, idx, val, g, rows, f)


def test_factored_q_all_equals_dense_forward_for_every_candidate():
    net, rng = _net(), np.random.default_rng(1)
    for _ in range(5):
        idx, val, g, cells, f = _decision(rng)
        x = torch.from_numpy(np.stack([dense_input(idx, val, g, c, f[k]) for k, c in enumerate(cells)]))
        with torch.no_grad():
            want = dense_forward(net, x).numpy()
            got = net.q_all(torch.from_numpy(idx), torch.from_numpy(val), torch.from_numpy(g),
                            torch.from_numpy(cells), torch.from_numpy(f)).numpy()
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(NumpyQ(net).q_all(idx, val, g, cells, f), want, rtol=1e-4, atol=1e-5)


def test_batched_forward_equals_dense_forward():
    net, rng = _net(), np.random.default_rng(2)
    decs = [_decision(rng, 3) for _ in range(4)]
    picks = [1, 0, 3, 2]
    idx = torch.from_numpy(np.concatenate([d[0] for d in decs]))
    offs = torch.tensor([0, 20, 40, 60])
    val = torch.from_numpy(np.concatenate([d[1] for d in decs]))
    g = torch.from_numpy(np.stack([d[2] for d in decs]))
    cells = torch.from_numpy(np.stack([d[3][a] for d, a in zip(decs, picks)]))
    f = torch.from_numpy(np.stack([d[4][a] for d, a in zip(decs, picks)]))
    x = torch.from_numpy(np.stack([dense_input(d[0], d[1], d[2], d[3][a], d[4][a]) for d, a in zip(decs, picks)]))
    with torch.no_grad():
        np.testing.assert_allclose(net(idx, offs, val, g, cells, f).numpy(), dense_forward(net, x).numpy(),
                                   rtol=1e-5, atol=1e-5)


def test_explore_row_is_the_all_zero_action_map_and_gets_no_gradient():
    net = _net()
    rng = np.random.default_rng(3)
    idx, val, g, cells, f = _decision(rng, 2)
    q = net.q_all(torch.from_numpy(idx), torch.from_numpy(val), torch.from_numpy(g), torch.from_numpy(cells),
                  torch.from_numpy(f))
    q.sum().backward()
    grad = net.act.weight.grad.to_dense()
    assert torch.all(grad[N_ACT] == 0) and torch.all(net.act.weight[N_ACT] == 0)
