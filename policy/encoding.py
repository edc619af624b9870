"""The shared observation/action encoding of the high level (paper Sec. IV-C, Fig. 2).

Both the discrete-event environment (`policy.discrete_event`) and the ground station build the policy's
input through this module from plain data (:class:`ObservationInput`), never from ground
truth. Three parts:

* ``encode_observation(inp)`` -> :class:`SparseObservation`: ``K_MAPS`` feature maps of the
  ``w1 x w2`` landscape (one value per map cell), kept sparse because only cells holding a
  known fire or an agent are non-zero; ``.dense()`` gives the ``(k, h, w)`` tensor of Fig. 2.
* ``action_options(inp)`` -> list of :class:`ActionOption`: index 0 = explore, index i =
  exploit known fire ``i - 1`` (re-exploiting a fire already acted on is allowed).
  ``action_map(inp, i)`` is the one-hot ``w1 x w2`` action map (all zeros for explore).
* ``global_features`` and ``action_features``: small dense vectors appended to the map input.
  Deviation from the paper (which feeds only the maps): a fully connected layer over one-hot
  cell maps cannot compute distances or waiting times, so each candidate also carries its
  travel time, its T_UB-based service estimate and its fire's state. This is how the low
  level's durations reach the learner (the paper's stated reason MA-SARTSA wins, Sec. VI-B).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass

import numpy as np

from .durations import TeamModel, exploit_duration_estimates

__all__ = [
    "K_MAPS",
    "N_GLOBAL",
    "N_ACTION_FEATURES",
    "TRAVEL_COLUMN",
    "SERVICED_COLUMN",
    "set_explore_return",
    "allowed_options",
    "MAP_NAMES",
    "MapSpec",
    "KnownFire",
    "TankerInfo",
    "ObservationInput",
    "SparseObservation",
    "ActionOption",
    "encode_observation",
    "action_options",
    "action_map",
    "action_cells",
    "global_features",
    "action_features",
    "fire_arrays",
]

MAP_NAMES = ("fire_intensity", "fire_uncertainty", "fire_service", "agents")
K_MAPS = len(MAP_NAMES)
N_GLOBAL = 4
N_ACTION_FEATURES = 9
TRAVEL_COLUMN = 2  # action_features' travel-time column (exploits; explore's with explore_return)
SERVICED_COLUMN = 6  # action_features' being-serviced column (a drop of the fire is in flight)

_INTENSITY_SCALE_KW_M = 1000.0
_TIME_SCALE_S = 100.0


@dataclass(frozen=True)
class MapSpec:
    width_cells: int
    height_cells: int
    cell_size_m: float

    @property
    def n_cells(self) -> int:
        return self.width_cells * self.height_cells

    @classmethod
    def from_scenario(cls, sc) -> MapSpec:
        return cls(sc.map.width_cells, sc.map.height_cells, sc.map.cell_size_m)

    def cell_index(self, e_m: float, n_m: float) -> int:
        """Row-major index ``iy * w + ix`` of the cell holding (e, n); clipped onto the map."""
        ix = min(max(int(math.floor(e_m / self.cell_size_m)), 0), self.width_cells - 1)
        iy = min(max(int(math.floor(n_m / self.cell_size_m)), 0), self.height_cells - 1)
        return iy * self.width_cells + ix


@dataclass(frozen=True)
class KnownFire:
    """One fire track as the team knows it (an estimate, never the truth)."""

    track_id: int
    e_m: float
    n_m: float
    intensity_kw_m: float
    pos_std_m: float
    exploited_count: int
    being_serviced: bool
    found_by: int = -1  # scout index, -1 = unknown/other source
    speed_m_s: float = 0.0  # estimated spread speed (for the alpha-quantile of T_UB)
    speed_std_m_s: float = 0.1


@dataclass(frozen=True)
class TankerInfo:
    e_m: float
    n_m: float
    free_at_s: float  # when it can start a new service (now or later)
    loads_left: int
    # The planner's view (issue 14): the compass heading it starts its next sortie with (at
    # (e_m, n_m), free_at_s) and its endurance left then. ``heading_rad=None``: no pose known,
    # the service feature falls back to the point-mass Case-2 bound (``paper_v1`` checkpoints).
    heading_rad: float | None = None
    battery_left_s: float = math.inf


@dataclass(frozen=True)
class ObservationInput:
    t_s: float
    map: MapSpec
    fires: tuple[KnownFire, ...]
    scouts_e_n: tuple[tuple[float, float], ...]
    tankers: tuple[TankerInfo, ...]
    agent_index: int
    explore_progress: float = 0.0  # share of the deciding scout's sweep already covered, [0, 1)
    # seconds the deciding scout needs to fly back to where its sweep resumes (0 on the sweep); a
    # feature only for nets trained with it (``TrainConfig.explore_return``)
    explore_return_s: float = 0.0


@dataclass(frozen=True)
class SparseObservation:
    """Non-zero entries of the ``(k, h, w)`` feature tensor, flat index ``f * h * w + cell`` (may repeat: add)."""

    index: np.ndarray  # int64, unique, sorted
    value: np.ndarray  # float32
    shape: tuple[int, int, int]

    def dense(self) -> np.ndarray:
        out = np.zeros(int(np.prod(self.shape)), dtype=np.float32)
        np.add.at(out, self.index, self.value)
        return out.reshape(self.shape)


@dataclass(frozen=True)
class ActionOption:
    index: int
    kind: str  # "explore" | "exploit"
    track_id: int = -1
    cell: int = -1


_FIRE_COLS = ("e_m", "n_m", "intensity_kw_m", "pos_std_m", "exploited_count", "speed_m_s", "speed_std_m_s",
              "serviced", "found_by")
_GET = operator.attrgetter("e_m", "n_m", "intensity_kw_m", "pos_std_m", "exploited_count", "speed_m_s",
                           "speed_std_m_s", "being_serviced", "found_by")


def fire_arrays(inp: ObservationInput) -> dict[str, np.ndarray]:
    """The known fires as columns (one pass over the dataclasses)."""
    me = inp.agent_index
    a = np.array([_GET(f) for f in inp.fires], dtype=float).reshape(-1, len(_FIRE_COLS))
    cols = {k: a[:, j] for j, k in enumerate(_FIRE_COLS)}
    cols["mine"] = (a[:, -1] == me).astype(float)
    cols["cell"] = _cells(inp.map, cols["e_m"], cols["n_m"])
    return cols


def _cells(m: MapSpec, e: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Row-major cell indices, clipped onto the map (same rule as ``MapSpec.cell_index``)."""
    ix = np.minimum(np.maximum(np.floor(e / m.cell_size_m), 0), m.width_cells - 1)
    iy = np.minimum(np.maximum(np.floor(n / m.cell_size_m), 0), m.height_cells - 1)
    return (iy * m.width_cells + ix).astype(np.int64)


def encode_observation(inp: ObservationInput, fa: dict | None = None) -> SparseObservation:
    """The k feature maps of Fig. 2 in sparse form.

    Entries may repeat a flat index (two fires in one cell); they add up, in ``dense()`` as in the
    network's first layer (which is linear in the maps), so no de-duplication is needed.
    """
    m = inp.map
    nc = m.n_cells
    fa = fire_arrays(inp) if fa is None else fa
    fc = fa["cell"]
    se = np.array([p[0] for p in inp.scouts_e_n] + [tk.e_m for tk in inp.tankers], dtype=float)
    sn = np.array([p[1] for p in inp.scouts_e_n] + [tk.n_m for tk in inp.tankers], dtype=float)
    ac = _cells(m, se, sn)
    agent_val = [1.0 if i == inp.agent_index else 0.5 for i in range(len(inp.scouts_e_n))]
    agent_val += [0.25 if tk.free_at_s <= inp.t_s else -0.25 for tk in inp.tankers]
    idx = np.concatenate([fc, nc + fc, 2 * nc + fc, 3 * nc + ac])
    val = np.concatenate([
        fa["intensity_kw_m"] / _INTENSITY_SCALE_KW_M,
        np.minimum(fa["pos_std_m"] / m.cell_size_m, 10.0) / 10.0,
        0.5 * np.minimum(fa["exploited_count"], 4) + fa["serviced"],
        np.asarray(agent_val, dtype=float),
    ]).astype(np.float32)
    keep = val != 0.0
    return SparseObservation(idx[keep], val[keep], (K_MAPS, m.height_cells, m.width_cells))


def action_options(inp: ObservationInput) -> list[ActionOption]:
    """Index 0 = explore; index i = exploit ``inp.fires[i - 1]``."""
    opts = [ActionOption(0, "explore")]
    for i, f in enumerate(inp.fires, start=1):
        opts.append(ActionOption(i, "exploit", f.track_id, inp.map.cell_index(f.e_m, f.n_m)))
    return opts


def action_cells(inp: ObservationInput, fa: dict | None = None) -> np.ndarray:
    """Cell of each option's one-hot action map; -1 for explore (the all-zero map)."""
    fa = fire_arrays(inp) if fa is None else fa
    return np.concatenate([[-1], fa["cell"]]).astype(np.int64)


def action_map(inp: ObservationInput, option: int) -> np.ndarray:
    """The ``(h, w)`` binary action map of Fig. 2 (right)."""
    a = np.zeros(inp.map.n_cells, dtype=np.float32)
    c = action_cells(inp)[option]
    if c >= 0:
        a[c] = 1.0
    return a.reshape(inp.map.height_cells, inp.map.width_cells)


def global_features(inp: ObservationInput, team: TeamModel, fa: dict | None = None) -> np.ndarray:
    fa = fire_arrays(inp) if fa is None else fa
    n_free = sum(1 for tk in inp.tankers if tk.free_at_s <= inp.t_s)
    return np.array(
        [
            inp.t_s / 3600.0,
            len(inp.fires) / 30.0,
            n_free / max(len(inp.tankers), 1),
            float(fa["intensity_kw_m"].sum()) / (10 * _INTENSITY_SCALE_KW_M),
        ],
        dtype=np.float32,
    )


def action_features(inp: ObservationInput, team: TeamModel, fa: dict | None = None) -> np.ndarray:
    """``(l + 1, N_ACTION_FEATURES)``: row 0 describes explore, row i exploit of fire i-1.

    Columns: is-explore, explore progress, travel time, intensity, position std, times exploited,
    being serviced, T_UB-based service time (best tanker, from the end of the observation),
    found by the deciding scout. Times in units of 100 s, intensities of 1000 kW/m. (The
    explore row's travel time stays 0 here; nets trained with ``TrainConfig.explore_return`` put
    ``inp.explore_return_s`` there: ``policy.sartsa.featurize_for``.)
    """
    fa = fire_arrays(inp) if fa is None else fa
    pe, pn = inp.scouts_e_n[inp.agent_index]
    travel, service = exploit_duration_estimates(pe, pn, fa["e_m"], fa["n_m"], fa["speed_m_s"], fa["speed_std_m_s"],
                                                 inp.tankers, inp.t_s, team)
    out = np.zeros((len(inp.fires) + 1, N_ACTION_FEATURES), dtype=np.float32)
    out[0, 0] = 1.0
    out[0, 1] = inp.explore_progress
    out[1:, 2] = travel / _TIME_SCALE_S
    out[1:, 3] = fa["intensity_kw_m"] / _INTENSITY_SCALE_KW_M
    out[1:, 4] = np.minimum(fa["pos_std_m"], 100.0) / 10.0
    out[1:, 5] = np.minimum(fa["exploited_count"], 4) / 2.0
    out[1:, 6] = fa["serviced"]
    out[1:, 7] = np.minimum(service, 3600.0) / _TIME_SCALE_S
    out[1:, 8] = fa["mine"]
    return out


def set_explore_return(f: np.ndarray, inp: ObservationInput) -> np.ndarray:
    """Put the return-to-sweep time into the explore row's travel column of ``f`` (in place; returns ``f``).

    For nets trained with ``TrainConfig.explore_return`` (issue 14's learner ablation): explore then
    costs, like an exploit, the flight to where it starts.
    """
    f[0, TRAVEL_COLUMN] = np.float32(min(inp.explore_return_s, 3600.0) / _TIME_SCALE_S)
    return f


def allowed_options(f: np.ndarray, mask_serviced: bool) -> np.ndarray:
    """Which of the ``l + 1`` options a scout may choose: all, or (``mask_serviced``) all but the
    fires with a drop in flight (the being-serviced column of :func:`action_features`). Explore always."""
    ok = np.ones(len(f), dtype=bool)
    if mask_serviced:
        ok[1:] = f[1:, SERVICED_COLUMN] == 0.0
    return ok
