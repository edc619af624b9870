"""Coarse + agent-relative landscape encoding (encoder ``coarse-relative-v2``; deviation, docs/POLICY.md).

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .encoding import _INTENSITY_SCALE_KW_M, MapSpec, ObservationInput, fire_arrays

__all__ = ["ENCODER_V1", "ENCODER_V2", "ENCODERS", "CoarseGrid", "relative_observation", "relative_action_rows"]

ENCODER_V1 = "landscape-v1"
ENCODER_V2 = "coarse-relative-v2"
ENCODERS = (ENCODER_V1, ENCODER_V2)
K_ABS = 4
K_EGO = 4


@dataclass(frozen=True)
class CoarseGrid:
    """Sizes of the v2 input: ``n_obs`` sparse observation inputs, ``n_act`` action rows (2 active per exploit)."""

    map: MapSpec
    pool: int

    @classmethod
    def for_map(cls, m: MapSpec, target_cells: int = 20) -> CoarseGrid:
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
