"""The learner's lazy Adam on the embedding tables, with the row updates compiled.

:class:`RowSparseAdam` is ``torch.optim.SparseAdam`` (same state, same state dict, same numbers bit
for bit: ``tests/policy/test_policy_optim.py``) whose step does the per-row moment and weight
updates in two compiled loops over the gradient's rows instead of ~15 sparse-tensor operations
(``sparse_mask``, sparse additions) per table. The gradient is still coalesced by torch and the
square root is still torch's (its vectorised ``sqrt`` is not the correctly rounded one numpy and
numba use, so the loops leave it to torch); every other operation is the same float32 operation
in the same order as ``torch.optim._functional.sparse_adam``:

    m' = m + (g - m)(1 - b1),  v' = v + (g^2 - v)(1 - b2),
    w' = w + (-lr sqrt(1 - b2^t) / (1 - b1^t)) * (m' / (sqrt(v') + eps))

where ``m'`` and ``v'`` are summed as ``update + old`` (the same float either way round).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import torch

__all__ = ["RowSparseAdam"]


@numba.njit(cache=True)
def _moments(rows, g, m, v, numer, s, c1, c2):
    """Rows ``rows`` of the moments ``m``, ``v`` updated in place; ``numer`` = new m, ``s`` = new v (per row)."""
    for k in range(rows.shape[0]):
        r = rows[k]
        for u in range(g.shape[1]):
            gv = g[k, u]
            om = m[r, u]
            um = (gv - om) * c1
            m[r, u] = om + um
            numer[k, u] = um + om
            ov = v[r, u]
            uv = (gv * gv - ov) * c2
            v[r, u] = ov + uv
            s[k, u] = uv + ov


@numba.njit(cache=True)
def _apply(rows, numer, denom, w, neg_step):
    """``w[rows] += neg_step * (numer / denom)``, row by row, in place."""
    for k in range(rows.shape[0]):
        r = rows[k]
        for u in range(numer.shape[1]):
            w[r, u] = w[r, u] + neg_step * (numer[k, u] / denom[k, u])


class RowSparseAdam(torch.optim.SparseAdam):
    """``torch.optim.SparseAdam`` for 2-D tables with row-sparse gradients (``nn.Embedding(sparse=True)``,
    ``nn.EmbeddingBag(sparse=True)``), float32 on the CPU; the row updates compiled (module docstring)."""

    @torch.no_grad()
    def step(self, closure=None):
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            beta1, beta2 = group["betas"]
            eps, lr = group["eps"], float(group["lr"])
            sign = -1.0 if group.get("maximize", False) else 1.0
            for p in group["params"]:
                if p.grad is None:
                    continue
                if not p.grad.is_sparse:
                    raise RuntimeError("SparseAdam does not support dense gradients, please consider Adam instead")
                if p.dim() != 2 or p.dtype != torch.float32 or p.device.type != "cpu" or p.grad.sparse_dim() != 1:
                    raise ValueError("RowSparseAdam updates float32 CPU tables with row-sparse gradients only")
                state = self.state[p]
                if len(state) == 0:
                    state["step"] = 0
                    state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                    state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["step"] += 1
                grad = (p.grad if sign > 0 else -p.grad).coalesce()  # the update is non-linear: unique rows
                values = grad._values()
                if values.numel() == 0:
                    continue
                rows = grad._indices()[0].numpy()
                values = values.contiguous()
                numer, s = torch.empty_like(values), torch.empty_like(values)
                _moments(rows, values.numpy(), state["exp_avg"].numpy(), state["exp_avg_sq"].numpy(), numer.numpy(),
                         s.numpy(), np.float32(1 - beta1), np.float32(1 - beta2))
                denom = s.sqrt_().add_(eps)  # torch's sqrt (see the module docstring)
                step = state["step"]
                step_size = lr * math.sqrt(1 - beta2 ** step) / (1 - beta1 ** step)
                _apply(rows, numer.numpy(), denom.numpy(), p.detach().numpy(), np.float32(-step_size))
        return loss
