"""Q(o, a) network of MA-SARTSA (paper Sec. VI: hidden layers 128 and 32, ReLU).

The input is ``x = [o_maps; g; a_map; f_a]`` (flattened k feature maps, global features,
one-hot action map, action features). The first layer is split by input part,
``W x + b = W_o o + W_g g + b + W_a[:, cell(a)] + W_f f_a``, so that:

* ``W_o o`` is an ``EmbeddingBag`` over the observation's few non-zero cells (sparse gradients),
* ``W_a[:, cell(a)]`` is one embedding row (row ``n_cells`` is the explore all-zero map, fixed 0),
* all ``l + 1`` candidates of one decision share ``W_o o + W_g g + b``, computed once.

:func:`dense_forward` is the plain dense forward of the same weights (for tests and the benchmark);
:class:`NumpyQ` is a float32 numpy copy used for acting (faster than torch for tiny batches).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

__all__ = ["FactoredQNet", "NumpyQ", "dense_forward", "dense_first_layer", "dense_input"]


class FactoredQNet(nn.Module):
    def __init__(self, n_cells: int, k_maps: int, n_global: int, n_action_features: int,
                 hidden1: int = 128, hidden2: int = 32):
        super().__init__()
        self.n_cells, self.k_maps = n_cells, k_maps
        self.n_global, self.n_action_features = n_global, n_action_features
        self.hidden1, self.hidden2 = hidden1, hidden2
        self.obs = nn.EmbeddingBag(k_maps * n_cells, hidden1, mode="sum", sparse=True)
        self.act = nn.Embedding(n_cells + 1, hidden1, padding_idx=n_cells, sparse=True)
        self.glob = nn.Linear(n_global, hidden1)  # carries the first layer's bias
        self.afeat = nn.Linear(n_action_features, hidden1, bias=False)
        self.l2 = nn.Linear(hidden1, hidden2)
        self.l3 = nn.Linear(hidden2, 1)
        with torch.no_grad():  # a dense layer's fan-in is huge; sparse inputs need visible weights
            self.obs.weight.normal_(0.0, 0.02)
            self.act.weight.normal_(0.0, 0.02)
            self.act.weight[n_cells].zero_()

    def arch(self) -> dict:
        return dict(n_cells=self.n_cells, k_maps=self.k_maps, n_global=self.n_global,
                    n_action_features=self.n_action_features, hidden1=self.hidden1, hidden2=self.hidden2)

    def _head(self, h1: torch.Tensor) -> torch.Tensor:
        return self.l3(torch.relu(self.l2(torch.relu(h1)))).squeeze(-1)

    def forward(self, obs_index, obs_offsets, obs_value, g, cells, f) -> torch.Tensor:
        """Batch of B (observation, action) pairs -> B Q-values. ``cells`` uses -1 for explore."""
        cells = torch.where(cells < 0, torch.full_like(cells, self.n_cells), cells)
        h1 = (self.obs(obs_index, obs_offsets, per_sample_weights=obs_value) + self.glob(g)
              + self.act(cells) + self.afeat(f))
        return self._head(h1)

    def q_all(self, obs_index, obs_value, g, cells, f) -> torch.Tensor:
        """All l + 1 candidates of ONE observation: shared part once, then one row each."""
        offs = torch.zeros(1, dtype=torch.long)
        base = self.obs(obs_index, offs, per_sample_weights=obs_value) + self.glob(g.unsqueeze(0))
        cells = torch.where(cells < 0, torch.full_like(cells, self.n_cells), cells)
        return self._head(base + self.act(cells) + self.afeat(f))


def dense_input(n_cells: int, k_maps: int, obs_index, obs_value, g, cell: int, f) -> np.ndarray:
    """The concatenated dense input ``[o_maps; g; a_map; f_a]`` of one pair."""
    o = np.zeros(k_maps * n_cells, dtype=np.float32)
    np.add.at(o, np.asarray(obs_index), obs_value)  # a repeated index adds, as in the EmbeddingBag
    a = np.zeros(n_cells, dtype=np.float32)
    if cell >= 0:
        a[cell] = 1.0
    return np.concatenate([o, np.asarray(g, np.float32), a, np.asarray(f, np.float32)])


def dense_first_layer(net: FactoredQNet) -> torch.Tensor:
    """The first layer's full ``(hidden1, k w h + G + w h + F)`` weight matrix of the dense network."""
    n = net.n_cells
    return torch.cat([net.obs.weight.T, net.glob.weight, net.act.weight[:n].T, net.afeat.weight], dim=1)


def dense_forward(net: FactoredQNet, x: torch.Tensor, w1: torch.Tensor | None = None) -> torch.Tensor:
    """Plain ``relu(W x + b)`` forward on dense inputs (``w1`` from :func:`dense_first_layer`)."""
    w1 = dense_first_layer(net) if w1 is None else w1
    h1 = torch.relu(x @ w1.T + net.glob.bias)
    return net.l3(torch.relu(net.l2(h1))).squeeze(-1)


class NumpyQ:
    """Inference-only float32 copy of a :class:`FactoredQNet` (all candidates at once)."""

    def __init__(self, net: FactoredQNet):
        sd = {k: v.detach().cpu().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        self.w_obs = sd["obs.weight"]
        self.w_act = sd["act.weight"]
        self.w_g, self.b1 = sd["glob.weight"].T.copy(), sd["glob.bias"]
        self.w_f = sd["afeat.weight"].T.copy()
        self.w2, self.b2 = sd["l2.weight"].T.copy(), sd["l2.bias"]
        self.w3, self.b3 = sd["l3.weight"][0].copy(), float(sd["l3.bias"][0])
        self.n_cells = net.n_cells

    def q_all(self, obs_index, obs_value, g, cells, f) -> np.ndarray:
        base = obs_value @ self.w_obs[obs_index] + g @ self.w_g + self.b1
        rows = np.where(cells < 0, self.n_cells, cells)
        h1 = np.maximum(base + self.w_act[rows] + f @ self.w_f, 0.0)
        h2 = np.maximum(h1 @ self.w2 + self.b2, 0.0)
        return h2 @ self.w3 + self.b3
