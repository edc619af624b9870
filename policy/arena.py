"""Contiguous storage of the replay items for the update (``policy.sartsa.ReplayBuffer``'s derived copy).

A replay batch used to be stacked from 2 x 64 scattered ``Features`` (many small numpy arrays each): in the
training loop that is mostly cache misses and per-array overhead. :class:`Arena` keeps, per item, one row of an
item table and, per distinct ``Features`` object, one record in a single pool of 32-bit words::

    [n_obs, n_cand, g (G), obs_index (n_obs), obs_value (n_obs), cells (n_cand x S), f (n_cand x F)]

(float32 fields stored by their bits, integers as int32). Item ``k``'s row holds its two record starts, ``a_i``,
``a_j``, ``done`` and the float64 bits of ``B_i`` and ``dt_i``. A ``Features`` that is both an item's next
observation and the following item's observation (one scout's timeline) is stored once when both items are
written together (``ReplayBuffer`` writes what was added since its last batch, about one episode). :meth:`Arena.gather`
copies a batch out with one compiled call; the arrays are those of the list-based stacking
(``policy.sartsa.ReplayBatch.from_items``), bit for bit: the stored values are the items' own values (int32
and float32 bit copies, exact; float64 bits).

The pool only grows between compactions, so a record stays valid while any item refers to it; when it is full,
:meth:`Arena.compact` copies the referenced records into a fresh pool (twice the size needed).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["Arena"]

_ROW = 8  # item table columns
_REC_I, _A_I, _REC_J, _A_J, _DONE, _B_BITS, _DT_BITS = range(7)


@numba.njit(cache=True)
def _write_records(pool, starts, n_obs, n_cand, g, idx, val, cells, f):
    """Write the records of ``len(starts)`` features at ``starts``; the fields are concatenated over features."""
    pf = pool.view(np.float32)
    n_g, n_s, n_f = g.shape[1], cells.shape[1], f.shape[1]
    o = 0
    c = 0
    for k in range(starts.shape[0]):
        p = starts[k]
        no, nc = n_obs[k], n_cand[k]
        pool[p] = no
        pool[p + 1] = nc
        p += 2
        for u in range(n_g):
            pf[p + u] = g[k, u]
        p += n_g
        for u in range(no):
            pool[p + u] = idx[o + u]
            pf[p + no + u] = val[o + u]
        p += 2 * no
        o += no
        for r in range(nc):
            for u in range(n_s):
                pool[p + u] = cells[c + r, u]
            p += n_s
            for u in range(n_f):
                pf[p + u] = f[c + r, u]
            p += n_f
        c += nc


@numba.njit(cache=True)
def _gather(pool, items, slots, n_g, n_s, n_f):
    """The batch of ``slots``: x_i (obs_index, offsets (n + 1), obs_value, g, cells[a_i], f[a_i]), the next
    observations with all candidates (obs_index, offsets, obs_value, g, cells, f, candidate offsets), ``B_i``,
    ``dt_i`` (float64), ``done`` and ``a_j``."""
    pf = pool.view(np.float32)
    n = slots.shape[0]
    i_offs = np.zeros(n + 1, dtype=np.int64)
    j_offs = np.zeros(n + 1, dtype=np.int64)
    c_offs = np.zeros(n + 1, dtype=np.int64)
    for k in range(n):
        row = items[slots[k]]
        i_offs[k + 1] = i_offs[k] + pool[row[0]]
        j_offs[k + 1] = j_offs[k] + pool[row[2]]
        c_offs[k + 1] = c_offs[k] + pool[row[2] + 1]
    i_idx = np.empty(i_offs[n], dtype=np.int64)
    i_val = np.empty(i_offs[n], dtype=np.float32)
    i_g = np.empty((n, n_g), dtype=np.float32)
    i_cells = np.empty((n, n_s), dtype=np.int64)
    i_f = np.empty((n, n_f), dtype=np.float32)
    j_idx = np.empty(j_offs[n], dtype=np.int64)
    j_val = np.empty(j_offs[n], dtype=np.float32)
    j_g = np.empty((n, n_g), dtype=np.float32)
    j_cells = np.empty((c_offs[n], n_s), dtype=np.int64)
    j_f = np.empty((c_offs[n], n_f), dtype=np.float32)
    b = np.empty(n, dtype=np.float64)
    dt = np.empty(n, dtype=np.float64)
    done = np.empty(n, dtype=np.bool_)
    a_j = np.empty(n, dtype=np.int64)
    bits = items.view(np.float64)
    w = n_s + n_f
    for k in range(n):
        s = slots[k]
        row = items[s]
        # observation i, and its chosen candidate's rows
        p = row[0]
        no, nc = pool[p], pool[p + 1]
        for u in range(n_g):
            i_g[k, u] = pf[p + 2 + u]
        q = p + 2 + n_g
        o = i_offs[k]
        for u in range(no):
            i_idx[o + u] = pool[q + u]
            i_val[o + u] = pf[q + no + u]
        a = row[1]
        if a < 0 or a >= nc:
            raise IndexError("replay action out of range")
        q += 2 * no + a * w
        for u in range(n_s):
            i_cells[k, u] = pool[q + u]
        for u in range(n_f):
            i_f[k, u] = pf[q + n_s + u]
        # observation j with all its candidates
        p = row[2]
        no, nc = pool[p], pool[p + 1]
        for u in range(n_g):
            j_g[k, u] = pf[p + 2 + u]
        q = p + 2 + n_g
        o = j_offs[k]
        for u in range(no):
            j_idx[o + u] = pool[q + u]
            j_val[o + u] = pf[q + no + u]
        q += 2 * no
        c = c_offs[k]
        for r in range(nc):
            for u in range(n_s):
                j_cells[c + r, u] = pool[q + u]
            for u in range(n_f):
                j_f[c + r, u] = pf[q + n_s + u]
            q += w
        if row[3] < 0 or row[3] >= nc:
            raise IndexError("replay action out of range")
        b[k] = bits[s, 5]
        dt[k] = bits[s, 6]
        done[k] = row[4] != 0
        a_j[k] = row[3]
    return (i_idx, i_offs, i_val, i_g, i_cells, i_f, j_idx, j_offs, j_val, j_g, j_cells, j_f, c_offs, b, dt, done,
            a_j)


@numba.njit(cache=True)
def _copy_records(pool, keep, out, n_g, n_s, n_f):
    """Copy the records starting at ``keep`` one after the other into ``out``; their new starts."""
    new = np.empty(keep.shape[0], dtype=np.int64)
    e = 0
    for k in range(keep.shape[0]):
        p = keep[k]
        m = 2 + n_g + 2 * pool[p] + pool[p + 1] * (n_s + n_f)
        new[k] = e
        out[e:e + m] = pool[p:p + m]
        e += m
    return new, e


class Arena:
    """The item table and record pool of a replay buffer of ``capacity`` slots (see the module docstring)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.items = np.zeros((capacity, _ROW), dtype=np.int64)
        self.n = 0  # slots 0 .. n - 1 hold items
        self.pool = np.zeros(0, dtype=np.int32)
        self.end = 0
        self.shape: tuple[int, int, int] | None = None  # G, S, F

    def write(self, slots: list[int], items: list) -> None:
        """Store ``items`` (replay tuples) in ``slots``."""
        if self.shape is None:
            f0 = items[0][0]
            self.shape = (f0.g.shape[0], f0.cells.shape[1], f0.f.shape[1])
        n_g, n_s, n_f = self.shape
        uniq: dict = {}  # id -> Features: one scout's next observation is also its next item's observation
        for it in items:
            uniq.setdefault(id(it[0]), it[0])
            uniq.setdefault(id(it[4]), it[4])
        new = list(uniq.values())
        starts_of: dict = {}
        if new:
            n_obs = np.fromiter((len(f.obs_index) for f in new), dtype=np.int64, count=len(new))
            n_cand = np.fromiter((len(f.f) for f in new), dtype=np.int64, count=len(new))
            size = 2 + n_g + 2 * n_obs + n_cand * (n_s + n_f)
            need = int(size.sum())
            if len(self.pool) - self.end < need:
                self.compact(need)
            starts = self.end + np.cumsum(size) - size
            val = np.concatenate([f.obs_value for f in new])
            g = np.concatenate([f.g for f in new]).reshape(len(new), n_g)
            f_all = np.concatenate([f.f for f in new])
            if val.dtype != np.float32 or g.dtype != np.float32 or f_all.dtype != np.float32:
                raise TypeError("replay features must be float32 (policy.sartsa.featurize_for)")
            idx = np.concatenate([f.obs_index for f in new])
            cells = np.concatenate([f.cells for f in new])
            if f_all.shape[1] != n_f or cells.shape[1] != n_s or len(cells) != len(f_all):
                raise ValueError("replay features of different shapes")
            if len(idx) and (idx.min() < 0 or idx.max() >= 2**31):
                raise ValueError("observation index out of the int32 range")
            _write_records(self.pool, starts, n_obs, n_cand, g, idx, val, cells.astype(np.int32), f_all)
            self.end += need
            for f, s in zip(new, starts.tolist()):
                starts_of[id(f)] = s
        self.n = max(self.n, max(slots) + 1)
        rows = np.empty((len(items), _ROW), dtype=np.int64)
        rows[:, _REC_I] = [starts_of[id(it[0])] for it in items]
        rows[:, _A_I] = [it[1] for it in items]
        rows[:, _REC_J] = [starts_of[id(it[4])] for it in items]
        rows[:, _A_J] = [it[5] for it in items]
        rows[:, _DONE] = [bool(it[6]) for it in items]
        fl = rows.view(np.float64)
        fl[:, _B_BITS] = [it[2] for it in items]
        fl[:, _DT_BITS] = [it[3] for it in items]
        rows[:, 7] = 0
        self.items[slots] = rows

    def compact(self, need: int) -> None:
        """Copy the records still referenced by the items in slots ``0 .. n - 1`` into a fresh pool with room
        for ``need`` more words."""
        n_g, n_s, n_f = self.shape
        t = self.items[:self.n]
        keep = np.unique(np.concatenate([t[:, _REC_I], t[:, _REC_J]]))
        used = int((2 + n_g + 2 * self.pool[keep] + self.pool[keep + 1] * (n_s + n_f)).sum()) if self.n else 0
        out = np.zeros(max(2 * (used + need), 4096), dtype=np.int32)
        new, self.end = _copy_records(self.pool, keep, out, n_g, n_s, n_f)
        self.pool = out
        t[:, _REC_I] = new[np.searchsorted(keep, t[:, _REC_I])]
        t[:, _REC_J] = new[np.searchsorted(keep, t[:, _REC_J])]

    def gather(self, slots: np.ndarray) -> tuple:
        """``_gather`` of ``slots`` (int64)."""
        n_g, n_s, n_f = self.shape
        return _gather(self.pool, self.items, np.ascontiguousarray(slots, dtype=np.int64), n_g, n_s, n_f)
