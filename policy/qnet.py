"""Q(o, a) network of MA-SARTSA (paper Sec. VI: hidden layers 128 and 32, ReLU).

The input is ``x = [o; g; a; f_a]`` (the ``n_obs_inputs`` coarse/egocentric map inputs of
``policy.relative``, global features, the multi-hot action map, action features). The first
layer is split by input part, ``W x + b = W_o o + W_g g + b + sum_s W_a[:, rows_s(a)] + W_f f_a``:

* ``W_o o`` is an ``EmbeddingBag`` over the observation's few non-zero inputs (sparse gradients),
* each candidate has ``action_slots = 2`` action rows (its absolute and its scout-relative
  coarse cell), summed; -1 = no row (explore: the all-zero map, row ``n_act``, fixed 0),
* all ``l + 1`` candidates of one decision share ``W_o o + W_g g + b``, computed once.

``cells`` is ``(B, 2)`` (one pair per candidate). The architecture fields (``encoder``,
``action_slots``, ``pool_cells``) are stored in every checkpoint's ``arch``.

:func:`dense_forward` is the plain dense forward of the same weights (for tests and the benchmark);
:class:`NumpyQ` is a float32 numpy copy used for acting (faster than torch for tiny batches);
:meth:`NumpyQ.expected_q_batch` computes the learner's "expected" targets of a whole replay batch in
one compiled call.
"""

from __future__ import annotations

import numba
import numpy as np
import torch
from torch import nn

from .relative import ENCODER

__all__ = ["FactoredQNet", "NumpyQ", "ACTION_SLOTS", "dense_forward", "dense_first_layer", "dense_input_rows"]

ACTION_SLOTS = 2  # action rows per candidate: absolute coarse cell + scout-relative cell


class FactoredQNet(nn.Module):
    """The Q network; built by ``policy.sartsa.make_net`` (sizes from the map and ``TrainConfig``)
    or from a checkpoint's ``arch`` (``policy.api.load_checkpoint``)."""

    def __init__(self, n_cells: int, k_maps: int, n_global: int, n_action_features: int, hidden1: int, hidden2: int,
                 *, n_obs_inputs: int, n_action_rows: int, pool_cells: int, encoder: str = ENCODER,
                 action_slots: int = ACTION_SLOTS):
        super().__init__()
        if encoder != ENCODER or action_slots != ACTION_SLOTS:
            raise ValueError(f"FactoredQNet knows only encoder {ENCODER!r} with {ACTION_SLOTS} action slots, got "
                             f"{encoder!r} with {action_slots}")
        self.n_cells, self.k_maps = n_cells, k_maps  # n_cells: the MAP's cells (checked against the scenario)
        self.n_global, self.n_action_features = n_global, n_action_features
        self.hidden1, self.hidden2 = hidden1, hidden2
        self.encoder, self.action_slots, self.pool_cells = encoder, action_slots, pool_cells
        self.n_obs = n_obs_inputs
        self.n_act = n_action_rows  # row n_act = "no action cell" (explore), fixed 0
        self.obs = nn.EmbeddingBag(self.n_obs, hidden1, mode="sum", sparse=True)
        self.act = nn.Embedding(self.n_act + 1, hidden1, padding_idx=self.n_act, sparse=True)
        self.glob = nn.Linear(n_global, hidden1)  # carries the first layer's bias
        self.afeat = nn.Linear(n_action_features, hidden1, bias=False)
        self.l2 = nn.Linear(hidden1, hidden2)
        self.l3 = nn.Linear(hidden2, 1)
        with torch.no_grad():  # a dense layer's fan-in is huge; sparse inputs need visible weights
            self.obs.weight.normal_(0.0, 0.02)
            self.act.weight.normal_(0.0, 0.02)  # (drawn, then zeroed: keeps the seeded runs' random streams)
            # measured on the 2000-episode round-1 run: rarely visited action rows keep their random init and
            # move Q by ~0.0035 (std over cells), 3x the learned cost of 100 s more travel; start at 0
            self.act.weight.zero_()

    def arch(self) -> dict:
        return dict(n_cells=self.n_cells, k_maps=self.k_maps, n_global=self.n_global,
                    n_action_features=self.n_action_features, hidden1=self.hidden1, hidden2=self.hidden2,
                    encoder=self.encoder, n_obs_inputs=self.n_obs, n_action_rows=self.n_act,
                    action_slots=self.action_slots, pool_cells=self.pool_cells)

    def _act_rows(self, cells: torch.Tensor) -> torch.Tensor:
        """Sum of each candidate's ``(B, slots)`` action rows; -1 entries map to the fixed zero row."""
        cells = torch.where(cells < 0, torch.full_like(cells, self.n_act), cells)
        return self.act(cells).sum(dim=-2)

    def _head(self, h1: torch.Tensor) -> torch.Tensor:
        return self.l3(torch.relu(self.l2(torch.relu(h1)))).squeeze(-1)

    def forward(self, obs_index, obs_offsets, obs_value, g, cells, f) -> torch.Tensor:
        """Batch of B (observation, action) pairs -> B Q-values. ``cells`` uses -1 for explore."""
        h1 = (self.obs(obs_index, obs_offsets, per_sample_weights=obs_value) + self.glob(g)
              + self._act_rows(cells) + self.afeat(f))
        return self._head(h1)

    def q_all(self, obs_index, obs_value, g, cells, f) -> torch.Tensor:
        """All l + 1 candidates of ONE observation: shared part once, then one row each."""
        offs = torch.zeros(1, dtype=torch.long)
        base = self.obs(obs_index, offs, per_sample_weights=obs_value) + self.glob(g.unsqueeze(0))
        return self._head(base + self._act_rows(cells) + self.afeat(f))


def dense_input_rows(n_obs: int, n_act: int, obs_index, obs_value, g, rows, f) -> np.ndarray:
    """Dense ``[o; g; a; f_a]`` with a multi-hot action part (one 1 per non-negative entry of ``rows``)."""
    o = np.zeros(n_obs, dtype=np.float32)
    np.add.at(o, np.asarray(obs_index), obs_value)  # a repeated index adds, as in the EmbeddingBag
    a = np.zeros(n_act, dtype=np.float32)
    r = np.atleast_1d(np.asarray(rows))
    a[r[r >= 0]] = 1.0
    return np.concatenate([o, np.asarray(g, np.float32), a, np.asarray(f, np.float32)])


def dense_first_layer(net: FactoredQNet) -> torch.Tensor:
    """The first layer's full ``(hidden1, n_obs + G + n_act + F)`` weight matrix of the dense network."""
    return torch.cat([net.obs.weight.T, net.glob.weight, net.act.weight[:net.n_act].T, net.afeat.weight], dim=1)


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
        self.n_cells, self.n_act = net.n_cells, net.n_act

    def q_all(self, obs_index, obs_value, g, cells, f) -> np.ndarray:
        """Q of all candidates (compiled loops; :meth:`q_all_numpy` is the readable reference)."""
        return _q_all_kernel(obs_index, obs_value, g, cells, f, self.w_obs, self.w_act, self.w_g, self.b1,
                             self.w_f, self.w2, self.b2, self.w3, self.b3)

    def expected_q_batch(self, obs_index, obs_offsets, obs_value, g, cells, f, cand_offsets, skip, eps: float,
                         mask_column: int) -> np.ndarray:
        """``(1 - eps) max_a Q(o, a) + eps mean_a Q(o, a)`` over the allowed candidates of each of B observations
        (float64; 0.0 where ``skip``), the float64 numbers of the per-item numpy form
        ``q = q_all(...).astype(float64); qa = q[ok]; (1 - eps) * qa.max() + eps * qa.mean()``, bit for bit.

        The B observations are stacked: item ``i``'s map inputs are ``obs_index[obs_offsets[i]:obs_offsets[i + 1]]``
        (``obs_offsets`` has B + 1 entries), its globals ``g[i]``, its candidates' rows
        ``cells[cand_offsets[i]:cand_offsets[i + 1]]`` and features ``f[...]``. A candidate ``c > 0`` is allowed
        unless ``mask_column >= 0`` and ``f[c, mask_column] != 0`` (``policy.encoding.allowed_options``).
        """
        return _expected_q_kernel(obs_index, obs_offsets, obs_value, g, cells, f, cand_offsets, skip, float(eps),
                                  int(mask_column), self.w_obs, self.w_act, self.w_g, self.b1, self.w_f, self.w2,
                                  self.b2, self.w3, self.b3)

    def q_all_numpy(self, obs_index, obs_value, g, cells, f) -> np.ndarray:
        base = obs_value @ self.w_obs[obs_index] + g @ self.w_g + self.b1
        rows = np.where(cells < 0, self.n_act, cells)
        h1 = np.maximum(base + self.w_act[rows].sum(axis=1) + f @ self.w_f, 0.0)
        h2 = np.maximum(h1 @ self.w2 + self.b2, 0.0)
        return h2 @ self.w3 + self.b3


def _q_all_loops(obs_index, obs_value, g, rows, f, w_obs, w_act, w_g, b1, w_f, w2, b2, w3, b3):
    """``NumpyQ.q_all_numpy`` as explicit loops (compiled): same float32 maths, another summation order."""
    h = w_obs.shape[1]
    base = b1.copy()
    for k in range(obs_index.shape[0]):
        v, r = obs_value[k], obs_index[k]
        for u in range(h):
            base[u] += v * w_obs[r, u]
    for k in range(g.shape[0]):
        v = g[k]
        for u in range(h):
            base[u] += v * w_g[k, u]
    n = rows.shape[0]
    h1 = np.empty((n, h), dtype=np.float32)
    for c in range(n):
        for u in range(h):
            h1[c, u] = base[u]
        for s in range(rows.shape[1]):
            r = rows[c, s]
            if r >= 0:
                for u in range(h):
                    h1[c, u] += w_act[r, u]
        for k in range(f.shape[1]):
            v = f[c, k]
            if v != 0.0:
                for u in range(h):
                    h1[c, u] += v * w_f[k, u]
        for u in range(h):
            if h1[c, u] < 0.0:
                h1[c, u] = 0.0
    h2 = h1 @ w2
    out = np.empty(n, dtype=np.float32)
    for c in range(n):
        acc = np.float32(b3)
        for u in range(h2.shape[1]):
            x = h2[c, u] + b2[u]
            if x > 0.0:
                acc += x * w3[u]
        out[c] = acc
    return out


_q_all_kernel = numba.njit(cache=True)(_q_all_loops)


@numba.njit(cache=True)
def _pairwise_block(a, lo, n):
    """numpy's ``pairwise_sum_DOUBLE`` of ``a[lo:lo + n]`` for ``n <= 128``: a plain loop from 0.0 below 8
    items, else 8 partial sums, combined as ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the rest."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    end8 = n - n % 8
    while i < end8:
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@numba.njit(cache=True)
def _pairwise_sum(a, lo, n):
    """numpy's float64 ``add.reduce`` of ``a[lo:lo + n]`` without the initial 0.0 (``pairwise_sum_DOUBLE``):
    :func:`_pairwise_block` up to 128 items, above that the sum of two halves, the first cut at a multiple of 8.

    The halving is done with an explicit stack, not recursion: a cached numba function that recurses
    crashed here when loaded from the cache (a fresh compile did not)."""
    if n <= 128:
        return _pairwise_block(a, lo, n)
    f_lo = np.empty(128, dtype=np.int64)  # frames: start, length, stage (0: new, 1: left done, 2: both done)
    f_n = np.empty(128, dtype=np.int64)
    f_st = np.empty(128, dtype=np.int64)
    vals = np.empty(128, dtype=np.float64)  # the finished sums, a stack
    f_lo[0], f_n[0], f_st[0] = lo, n, 0
    sp, vp = 1, 0
    while sp > 0:
        t = sp - 1
        s0, m, st = f_lo[t], f_n[t], f_st[t]
        if m <= 128:
            vals[vp] = _pairwise_block(a, s0, m)
            vp += 1
            sp -= 1
            continue
        m2 = m // 2
        m2 -= m2 % 8
        if st == 0:
            f_st[t] = 1
            f_lo[sp], f_n[sp], f_st[sp] = s0, m2, 0
            sp += 1
        elif st == 1:
            f_st[t] = 2
            f_lo[sp], f_n[sp], f_st[sp] = s0 + m2, m - m2, 0
            sp += 1
        else:
            vals[vp - 2] = vals[vp - 2] + vals[vp - 1]
            vp -= 1
            sp -= 1
    return vals[0]


@numba.njit(cache=True)
def _expected_q_kernel(obs_index, obs_off, obs_value, g, cells, f, cand_off, skip, eps, mask_column,
                       w_obs, w_act, w_g, b1, w_f, w2, b2, w3, b3):
    """:meth:`NumpyQ.expected_q_batch`: per item, the compiled ``q_all`` (same kernel, same numbers), then the
    allowed values as float64, their max (NaN propagates, as ``ndarray.max``) and numpy's mean (0.0 + pairwise
    sum, divided by the count)."""
    n = g.shape[0]
    out = np.zeros(n, dtype=np.float64)
    for i in range(n):
        if skip[i]:
            continue
        c0, c1 = cand_off[i], cand_off[i + 1]
        q = _q_all_kernel(obs_index[obs_off[i]:obs_off[i + 1]], obs_value[obs_off[i]:obs_off[i + 1]], g[i],
                          cells[c0:c1], f[c0:c1], w_obs, w_act, w_g, b1, w_f, w2, b2, w3, b3)
        qa = np.empty(c1 - c0, dtype=np.float64)
        k = 0
        for c in range(c1 - c0):
            if c == 0 or mask_column < 0 or f[c0 + c, mask_column] == 0.0:
                qa[k] = np.float64(q[c])
                k += 1
        mx = qa[0]
        for c in range(1, k):
            x = qa[c]
            if x > mx or np.isnan(x):
                if not np.isnan(mx):
                    mx = x
        mean = (0.0 + _pairwise_sum(qa, 0, k)) / k
        out[i] = (1.0 - eps) * mx + eps * mean
    return out
