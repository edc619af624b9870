"""Coarse + agent-relative landscape encoding (encoder ``coarse-relative-v2``, the only one; deviation, docs/POLICY.md).

Still the paper's landscape idea (Fig. 2: k feature maps plus a one-hot action map), on two grids:

* an **absolute coarse grid**: the ``w1 x w2`` map pooled ``pool x pool`` (sum pooling; about
  20 x 20 cells), the same 4 maps as ``policy.encoding`` (intensity, position std, service state,
  agents);
* an **egocentric grid** centred on the deciding scout, ``(2 gw - 1) x (2 gh - 1)`` coarse cells
  (every map cell fits at every scout position, no clipping): fire intensity, service state, other
  scouts, tankers (+-0.25 free/busy), at their offset from the scout.

The one-hot action is given on both grids (two active rows: the target's absolute coarse cell and
its offset cell from the scout; explore = both rows zero). Why: with one-hot cells of a 100 x 100
map the network needs separate weights for each of 10 000 cells and the shipped 2000-episode run
could not tell a fire next to the scout from one across the map; on the egocentric grid "a fire
two coarse cells away" is ONE weight row shared by every scout position, and the first layer has
~1 M instead of ~5 M weights. The first layer stays linear in these one-hot/sparse inputs, so the
factored one-pass evaluation of all l + 1 candidates (``policy.qnet``) is unchanged.

The full-grid encoder ``landscape-v1`` and the v3 variant (v2 plus the nearest other scout's
flight time) did not ship and were removed; git tag ``experiments-round3`` still has them.
"""

from __future__ import annotations

import itertools
import math
import operator
from dataclasses import dataclass

import numba
import numpy as np

from .durations import planner_bound_nb, planner_constants, planner_service_bounds_fast
from .encoding import _FIRE_COLS, _GET, _INTENSITY_SCALE_KW_M, N_ACTION_FEATURES, MapSpec, ObservationInput, fire_arrays

__all__ = ["ENCODER", "COARSE_TARGET_CELLS", "CoarseGrid", "relative_observation", "relative_action_rows",
           "FastEncoderV2"]

ENCODER = "coarse-relative-v2"  # the name checkpoints carry in ``arch.encoder``
COARSE_TARGET_CELLS = 20  # the coarse grid has about this many cells per side
K_ABS = 4
K_EGO = 4


@dataclass(frozen=True)
class CoarseGrid:
    """Sizes of the v2 input: ``n_obs`` sparse observation inputs, ``n_act`` action rows (2 active per exploit)."""

    map: MapSpec
    pool: int

    @classmethod
    def for_map(cls, m: MapSpec, target_cells: int = COARSE_TARGET_CELLS) -> CoarseGrid:
        return cls(m, max(1, math.ceil(max(m.width_cells, m.height_cells) / target_cells)))

    @property
    def gw(self) -> int:
        return math.ceil(self.map.width_cells / self.pool)

    @property
    def gh(self) -> int:
        return math.ceil(self.map.height_cells / self.pool)

    @property
    def n_abs(self) -> int:
        return self.gw * self.gh

    @property
    def ew(self) -> int:
        return 2 * self.gw - 1

    @property
    def n_ego(self) -> int:
        return self.ew * (2 * self.gh - 1)

    @property
    def n_obs(self) -> int:
        return K_ABS * self.n_abs + K_EGO * self.n_ego

    @property
    def n_act(self) -> int:
        return self.n_abs + self.n_ego

    def coarse_xy(self, e_m: np.ndarray, n_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Coarse column/row of map points (clipped onto the map like ``MapSpec.cell_index``)."""
        m = self.map
        ix = np.clip(np.floor(np.asarray(e_m, float) / m.cell_size_m), 0, m.width_cells - 1).astype(np.int64)
        iy = np.clip(np.floor(np.asarray(n_m, float) / m.cell_size_m), 0, m.height_cells - 1).astype(np.int64)
        return ix // self.pool, iy // self.pool

    def abs_cell(self, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
        return cy * self.gw + cx

    def ego_cell(self, cx: np.ndarray, cy: np.ndarray, sx: int, sy: int) -> np.ndarray:
        """Offset cell from the scout's coarse cell ``(sx, sy)``: offsets in ``[-(g - 1), g - 1]``."""
        return (cy - sy + self.gh - 1) * self.ew + (cx - sx + self.gw - 1)


def _agents(inp: ObservationInput) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions and map values of scouts then tankers; masks of the OTHER scouts and of the tankers."""
    se = np.array([p[0] for p in inp.scouts_e_n] + [tk.e_m for tk in inp.tankers], dtype=float)
    sn = np.array([p[1] for p in inp.scouts_e_n] + [tk.n_m for tk in inp.tankers], dtype=float)
    ns = len(inp.scouts_e_n)
    val = [1.0 if i == inp.agent_index else 0.5 for i in range(ns)]
    val += [0.25 if tk.free_at_s <= inp.t_s else -0.25 for tk in inp.tankers]
    k = np.arange(len(val))
    # the deciding scout is always at the egocentric centre: it carries no information there
    return se, sn, np.asarray(val, dtype=float), (k < ns) & (k != inp.agent_index), k >= ns


def relative_observation(inp: ObservationInput, grid: CoarseGrid, fa: dict | None = None):
    """Sparse ``(index, value)`` of the 4 absolute coarse maps followed by the 4 egocentric maps.

    Repeated indices (several fires in one coarse cell) add up, as in ``SparseObservation``.
    """
    fa = fire_arrays(inp) if fa is None else fa
    na, ne = grid.n_abs, grid.n_ego
    fx, fy = grid.coarse_xy(fa["e_m"], fa["n_m"])
    se, sn, aval, scouts, tankers = _agents(inp)
    ax, ay = grid.coarse_xy(se, sn)
    sx, sy = int(ax[inp.agent_index]), int(ay[inp.agent_index])
    fabs, fego = grid.abs_cell(fx, fy), grid.ego_cell(fx, fy, sx, sy)
    aabs, aego = grid.abs_cell(ax, ay), grid.ego_cell(ax, ay, sx, sy)
    inten = fa["intensity_kw_m"] / _INTENSITY_SCALE_KW_M
    serv = 0.5 * np.minimum(fa["exploited_count"], 4) + fa["serviced"]
    e0 = K_ABS * na
    idx = np.concatenate([fabs, na + fabs, 2 * na + fabs, 3 * na + aabs,
                          e0 + fego, e0 + ne + fego, e0 + 2 * ne + aego[scouts], e0 + 3 * ne + aego[tankers]])
    val = np.concatenate([inten, np.minimum(fa["pos_std_m"] / inp.map.cell_size_m, 10.0) / 10.0, serv, aval,
                          inten, serv, aval[scouts], aval[tankers]])
    val = val.astype(np.float32)
    keep = val != 0.0
    return idx[keep].astype(np.int64), val[keep]


def relative_action_rows(inp: ObservationInput, grid: CoarseGrid, fa: dict | None = None) -> np.ndarray:
    """``(l + 1, 2)`` action rows: ``[abs coarse cell, n_abs + egocentric cell]``; explore = ``[-1, -1]``."""
    fa = fire_arrays(inp) if fa is None else fa
    fx, fy = grid.coarse_xy(fa["e_m"], fa["n_m"])
    pe, pn = inp.scouts_e_n[inp.agent_index]
    sx, sy = grid.coarse_xy(np.array([pe]), np.array([pn]))
    rows = np.full((len(fx) + 1, 2), -1, dtype=np.int64)
    rows[1:, 0] = grid.abs_cell(fx, fy)
    rows[1:, 1] = grid.n_abs + grid.ego_cell(fx, fy, int(sx[0]), int(sy[0]))
    return rows


class FastEncoderV2:
    """The whole ``coarse-relative-v2`` network input of one decision, compiled (numba).

    Same numbers, in the same order and dtypes, as ``relative_observation`` +
    ``relative_action_rows`` + ``encoding.global_features`` + ``encoding.action_features`` (the
    readable reference, kept for tests: ``tests/policy/test_policy_fast_encoder.py`` checks bit
    equality over whole episodes of every shipped scenario). It exists because the prediction
    budget is ~40 us per decision (``make bench``); the reference spends ~140 us, almost all of it
    numpy call overhead on ~20-element arrays. Returns ``(obs_index, obs_value, g, rows, f)``.

    The kernel holds a compiled copy of two formulas that live elsewhere: the point-mass T_UB
    service column is ``policy.durations.service_time_bounds`` (itself ``planner.bounds.case2_bounds``,
    tested bit-equal) and the features are ``encoding.action_features``. The copy may stay only
    because the fast-encoder test holds it bit-equal to those readable versions. With tankers that
    carry a pose, the service column is the planner's bound, computed by the compiled form that lives
    in ``policy.durations`` (``planner_bound_nb``, tested bit-equal to ``planner_service_bounds``).
    """

    def __init__(self, grid: CoarseGrid, team):
        self.grid, self.team = grid, team
        m = grid.map
        self.fconst = np.array([m.cell_size_m, team.scout_speed_m_s, team.observe_time_s, team.tanker_speed_m_s,
                                team.z_alpha, team.airbase_e_m, team.airbase_n_m, team.reload_time_s], dtype=float)
        self.iconst = np.array([m.width_cells - 1, m.height_cells - 1, grid.pool, grid.gw, grid.gh, grid.ew,
                                grid.n_abs, grid.n_ego], dtype=np.int64)
        self.pconst = planner_constants(team) if team.planner is not None else None
        self.n_obs = grid.n_obs  # every observation index is below this (coarse cells are clipped onto the map)

    def rows(self, inp: ObservationInput, pose: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """The kernel's inputs: fire, scout and tanker rows as arrays, and whether the service
        column is the planner's bound (tankers with a pose: issue 14's first-point bound,
        ``policy.durations.planner_bound_nb`` inside the kernel) or the point-mass Case-2 one.
        ``pose=False``: the tankers' headings are ignored (the rows of the same input with every
        ``heading_rad`` None, without building that input)."""
        n = len(inp.fires)
        k = len(_FIRE_COLS)  # the kernel reads these columns by position
        a = np.fromiter(itertools.chain.from_iterable(map(_GET, inp.fires)), float, k * n).reshape(n, k)
        sc = np.fromiter(itertools.chain.from_iterable(inp.scouts_e_n), float, 2 * len(inp.scouts_e_n)).reshape(-1, 2)
        tankers = inp.tankers
        planner = pose and self.pconst is not None and all(t.heading_rad is not None for t in tankers)
        tk = np.fromiter(itertools.chain.from_iterable(map(_TK_GET if planner else _TK_GET_NO_POSE, tankers)), float,
                         6 * len(tankers)).reshape(-1, 6)
        return a, sc, tk, planner

    def __call__(self, inp: ObservationInput, pose: bool = True):
        """The network input of ``inp``; ``pose=False``: as if no tanker had a heading (see :meth:`rows`)."""
        a, sc, tk, planner = self.rows(inp, pose)
        *out, n_search = _encode_v2(a, sc, tk, inp.agent_index, float(inp.t_s), float(inp.explore_progress),
                                    self.fconst, self.iconst, self.pconst if planner else _NO_PLANNER, planner)
        if n_search:  # rare: a tanker's leg needs the heading search (plain Python); the whole column again
            pe, pn = inp.scouts_e_n[inp.agent_index]
            travel = np.hypot(a[:, 0] - pe, a[:, 1] - pn) / self.team.scout_speed_m_s
            ready = float(inp.t_s) + travel + self.team.observe_time_s
            serv = planner_service_bounds_fast(inp.tankers, a[:, 0], a[:, 1], a[:, 5], a[:, 6], ready, self.team,
                                               self.pconst)
            out[4][1:, 7] = (np.minimum(serv, 3600.0) / 100.0).astype(np.float32)
        return out


_TK_GET = operator.attrgetter("e_m", "n_m", "free_at_s", "loads_left", "heading_rad", "battery_left_s")
# without a pose the kernel never reads the heading column: any number fills it (``heading_rad`` is None)
_TK_GET_NO_POSE = operator.attrgetter("e_m", "n_m", "free_at_s", "loads_left", "loads_left", "battery_left_s")
_NO_PLANNER = np.zeros(11)  # (unused planner constants)


def _coarse(x: float, y: float, cs: float, w1: int, h1: int, pool: int):
    ix = min(max(math.floor(x / cs), 0.0), float(w1))
    iy = min(max(math.floor(y / cs), 0.0), float(h1))
    return int(ix) // pool, int(iy) // pool


def _encode_v2_py(a, sc, tk, me, t, progress, fc, ic, pc, planner):
    """Kernel of :class:`FastEncoderV2` (compiled with numba below; this plain function is the same code)."""
    cs, v_scout, t_obs, v_tk, z_alpha, base_e, base_n, reload_s = fc[0], fc[1], fc[2], fc[3], fc[4], fc[5], fc[6], fc[7]
    w1, h1, pool, gw, gh, ew, na, ne = ic[0], ic[1], ic[2], ic[3], ic[4], ic[5], ic[6], ic[7]
    nf, ns, nt = a.shape[0], sc.shape[0], tk.shape[0]
    e0 = 4 * na
    sx, sy = _coarse(sc[me, 0], sc[me, 1], cs, w1, h1, pool)
    cap = 6 * nf + 2 * ns + 2 * nt
    idx = np.empty(cap, dtype=np.int64)
    val = np.empty(cap, dtype=np.float32)
    rows = np.empty((nf + 1, 2), dtype=np.int64)
    rows[0, 0] = -1
    rows[0, 1] = -1
    fabs = np.empty(nf, dtype=np.int64)
    fego = np.empty(nf, dtype=np.int64)
    inten = np.empty(nf)
    serv = np.empty(nf)
    for j in range(nf):
        cx, cy = _coarse(a[j, 0], a[j, 1], cs, w1, h1, pool)
        fabs[j] = cy * gw + cx
        fego[j] = (cy - sy + gh - 1) * ew + (cx - sx + gw - 1)
        inten[j] = a[j, 2] / 1000.0
        serv[j] = 0.5 * min(a[j, 4], 4.0) + a[j, 7]
        rows[j + 1, 0] = fabs[j]
        rows[j + 1, 1] = na + fego[j]
    aval = np.empty(ns + nt)
    acx = np.empty(ns + nt, dtype=np.int64)
    acy = np.empty(ns + nt, dtype=np.int64)
    n_free = 0
    for k in range(ns + nt):
        if k < ns:
            x, y = sc[k, 0], sc[k, 1]
            aval[k] = 1.0 if k == me else 0.5
        else:
            x, y = tk[k - ns, 0], tk[k - ns, 1]
            free = tk[k - ns, 2] <= t
            aval[k] = 0.25 if free else -0.25
            n_free += 1 if free else 0
        acx[k], acy[k] = _coarse(x, y, cs, w1, h1, pool)
    m = 0
    # order of the reference: 3 absolute fire maps, absolute agents, 2 egocentric fire maps, other scouts, tankers
    for blk in range(3):
        for j in range(nf):
            if blk == 0:
                v = inten[j]
            elif blk == 1:
                v = min(a[j, 3] / cs, 10.0) / 10.0
            else:
                v = serv[j]
            v32 = np.float32(v)
            if v32 != 0.0:
                idx[m] = blk * na + fabs[j]
                val[m] = v32
                m += 1
    for k in range(ns + nt):
        v32 = np.float32(aval[k])
        if v32 != 0.0:
            idx[m] = 3 * na + acy[k] * gw + acx[k]
            val[m] = v32
            m += 1
    for blk in range(2):
        for j in range(nf):
            v32 = np.float32(inten[j] if blk == 0 else serv[j])
            if v32 != 0.0:
                idx[m] = e0 + blk * ne + fego[j]
                val[m] = v32
                m += 1
    for k in range(ns + nt):
        if k == me:
            continue
        v32 = np.float32(aval[k])
        if v32 != 0.0:
            off = e0 + 2 * ne if k < ns else e0 + 3 * ne
            idx[m] = off + (acy[k] - sy + gh - 1) * ew + (acx[k] - sx + gw - 1)
            val[m] = v32
            m += 1
    g = np.empty(4, dtype=np.float32)
    g[0] = t / 3600.0
    g[1] = nf / 30.0
    g[2] = n_free / max(nt, 1)
    tot = 0.0
    for j in range(nf):
        tot += a[j, 2]
    g[3] = tot / 10000.0
    f = np.zeros((nf + 1, N_ACTION_FEATURES), dtype=np.float32)
    f[0, 0] = 1.0
    f[0, 1] = progress
    pe, pn = sc[me, 0], sc[me, 1]
    n_search = 0
    for j in range(nf):
        travel = math.hypot(a[j, 0] - pe, a[j, 1] - pn) / v_scout
        ready = t + travel + t_obs
        zeta = max(a[j, 5], 0.0) + z_alpha * max(a[j, 6], 0.0)
        best = math.inf  # compiled copy of durations.service_time_bounds (see the class docstring)
        if planner:  # durations.planner_service_bounds, compiled (the one compiled form, shared)
            best, searched = planner_bound_nb(a[j, 0], a[j, 1], a[j, 5], a[j, 6], ready, tk, pc)
            n_search += 1 if searched else 0
        elif v_tk > zeta:
            for k in range(nt):
                t0 = max(ready, tk[k, 2])
                te, tn = tk[k, 0], tk[k, 1]
                if tk[k, 3] <= 0:
                    t0 = t0 + math.hypot(base_e - te, base_n - tn) / v_tk + reload_s
                    te, tn = base_e, base_n
                wait = t0 - ready
                b = wait + (math.hypot(a[j, 0] - te, a[j, 1] - tn) + zeta * wait) / (v_tk - zeta)
                best = min(best, b)
        r = j + 1
        f[r, 2] = travel / 100.0
        f[r, 3] = inten[j]
        f[r, 4] = min(a[j, 3], 100.0) / 10.0
        f[r, 5] = min(a[j, 4], 4.0) / 2.0
        f[r, 6] = a[j, 7]
        f[r, 7] = min(best, 3600.0) / 100.0
        f[r, 8] = 1.0 if a[j, 8] == me else 0.0
    return idx[:m].copy(), val[:m].copy(), g, rows, f, n_search


_coarse = numba.njit(cache=True)(_coarse)
_encode_v2 = numba.njit(cache=True)(_encode_v2_py)
