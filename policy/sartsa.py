"""MA-SARTSA (paper Sec. IV-E, Alg. 1): SARSA over per-agent timelines of a discrete-event MA-POSMDP.

Each scout keeps its own timeline. When scout i decides at ``t_j`` after its previous decision
at ``t_i``, the transition ``<o_i, a_i, dt = t_j - t_i, B_i, o_j, a_j>`` (Eq. 8) is stored, where
the reward buffer ``B_i`` holds every team reward that arrived in ``(t_i, t_j]``, each discounted
to ``t_i``: ``B_i = sum_k gamma^(t_k - t_i) r_k`` (Alg. 1 line 5; Eq. 9 with its typo fixed).
The SARSA target is ``B_i + gamma^(t_j - t_i) Q*(o_j, a_j)`` with the target network Q*; the last
transition of an episode has no bootstrap. Rewards are divided by 100 inside the learner so that
Q is of order one.

Deviations (docs/POLICY.md): replay over stored SARSA tuples as in Alg. 1 (so the bootstrap action
a_j is the behaviour action, as in SARSA); sparse ("lazy") Adam on the two embedding tables, which
updates only rows that appear in a batch; behaviour epsilon decays linearly; the observation and
action are encoded by ``coarse-relative-v2`` (``policy.relative``: coarse + scout-centred maps);
scout i's reward buffer holds only the rewards of the drops it ordered (``credit = "own"``,
shipped) or, as in the paper, every team reward (``"team"``). The other encoders, credit modes and
the guided behaviour policy did not ship and were removed (git tag ``experiments-round3``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .arena import Arena
from .baselines import Myopic
from .durations import TeamModel
from .encoding import (
    K_MAPS,
    N_ACTION_FEATURES,
    N_GLOBAL,
    SERVICED_COLUMN,
    MapSpec,
    ObservationInput,
    action_features,
    allowed_options,
    fire_arrays,
    global_features,
    set_explore_return,
)
from .optim import RowSparseAdam
from .qnet import FactoredQNet, NumpyQ
from .relative import (
    COARSE_TARGET_CELLS,
    CoarseGrid,
    FastEncoderV2,
    relative_action_rows,
    relative_observation,
)

__all__ = ["TrainConfig", "Features", "BEHAVIOURS", "behaviour_choice", "featurize", "featurize_reference",
           "featurize_for", "encoder_for", "make_net", "ReplayBuffer", "ReplayBatch",
           "Learner", "REWARD_SCALE", "CREDITS", "TARGETS", "choose_action", "greedy_action"]

REWARD_SCALE = 0.01
CREDITS = ("own", "team")  # whose rewards enter scout i's buffer B_i (TrainConfig.credit)
TARGETS = ("sarsa", "expected")  # TrainConfig.target: the bootstrap of the Eq. 9 target
BEHAVIOURS = ("egreedy", "myopic")  # TrainConfig.behaviour: the non-random part of the behaviour policy


@dataclass(frozen=True)
class TrainConfig:
    episodes: int = 6000
    seed: int = 0
    lr: float = 1e-3
    lr_end: float | None = None  # None: constant lr (paper); else linear decay from lr to lr_end over the run
    # None: learn with the scenario's gamma_per_s (the evaluation's); else a shorter learning horizon (per second)
    train_gamma_per_s: float | None = None
    batch_size: int = 64
    updates_per_episode: int = 24
    replay_capacity: int = 40_000
    warmup_transitions: int = 1_000
    target_update_interval: int = 50  # ~ every 2 episodes: values must propagate along ~170-step chains
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_fraction: float = 0.6  # epsilon reaches eps_end after this share of the episodes
    hidden1: int = 128
    hidden2: int = 32
    eval_every: int = 0  # 0: no greedy evaluation episodes during training
    coarse_target_cells: int = COARSE_TARGET_CELLS  # the coarse grid has about this many cells per side
    # Whose rewards enter scout i's buffer B_i. "own" (shipped, docs/POLICY.md "Credit assignment"): only the rewards
    # of drops scout i ordered; "team": every team reward (the paper's Eq. 8). Evaluation is always the team's.
    credit: str = "own"
    # Learner changes of issue 14's ablation (docs/results/issue14/learner_ablation/); all off = the paper's learner.
    # mask_serviced: a scout may not choose a fire that has a drop in flight (behaviour, greedy, targets, and the
    # trained policy wherever it flies). target: "sarsa" bootstraps on the behaviour action a_j (Alg. 1);
    # "expected" on the expectation of Q*(o_j, .) under the epsilon-greedy policy of the current episode.
    # explore_return: the explore option's travel feature is the flight back to the sweep (ObservationInput).
    mask_serviced: bool = False
    target: str = "sarsa"
    explore_return: bool = False
    # The behaviour's non-random part (share 1 - epsilon). "egreedy": the greedy option of Q (Alg. 1). "myopic": the
    # myopic heuristic's choice among the allowed options, so that SARSA evaluates epsilon-noisy myopic and the net's
    # greedy policy is one step of policy improvement over it (docs/results/issue14/improve_myopic/).
    behaviour: str = "egreedy"

    def __post_init__(self):
        if self.credit not in CREDITS:
            raise ValueError(f"credit must be one of {CREDITS}, got {self.credit!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {self.target!r}")
        if self.behaviour not in BEHAVIOURS:
            raise ValueError(f"behaviour must be one of {BEHAVIOURS}, got {self.behaviour!r}")
        if self.behaviour != "egreedy" and self.target == "expected":
            raise ValueError("the expected target averages over the epsilon-greedy policy of Q; with behaviour "
                             f"{self.behaviour!r} use target 'sarsa'")
        for name in ("eps_start", "eps_end"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not self.eps_decay_fraction > 0.0:
            raise ValueError(f"eps_decay_fraction must be > 0, got {self.eps_decay_fraction}")

    def learning_rate(self, episode: int) -> float:
        if self.lr_end is None:
            return self.lr
        f = min(episode / max(self.episodes - 1, 1), 1.0)
        return self.lr + f * (self.lr_end - self.lr)

    def epsilon(self, episode: int) -> float:
        n = max(self.episodes * self.eps_decay_fraction, 1.0)
        f = min(episode / n, 1.0)
        return self.eps_start + f * (self.eps_end - self.eps_start)


@dataclass(frozen=True)
class Features:
    """One decision's network input: sparse maps, global vector, and every candidate's action part."""

    obs_index: np.ndarray
    obs_value: np.ndarray
    g: np.ndarray
    cells: np.ndarray  # (l + 1, 2) action rows, -1 = none
    f: np.ndarray  # (l + 1, N_ACTION_FEATURES)


def _grid(m: MapSpec, pool: int | None) -> CoarseGrid:
    return CoarseGrid.for_map(m) if pool is None else CoarseGrid(m, pool)


def featurize(inp: ObservationInput, team: TeamModel, pool: int | None = None) -> Features:
    """The network input of one decision (compiled encoder); ``pool``: a net's ``pool_cells``, default the map's.

    The hot paths (acting, training) keep one compiled encoder per net: :func:`featurize_for`.
    """
    return Features(*FastEncoderV2(_grid(inp.map, pool), team)(inp))


def featurize_reference(inp: ObservationInput, team: TeamModel, pool: int | None = None,
                        explore_return: bool = False) -> Features:
    """Same as :func:`featurize` / :func:`featurize_for`, built from the readable per-part encoders
    (the tests' reference)."""
    fa = fire_arrays(inp)
    grid = _grid(inp.map, pool)
    idx, val = relative_observation(inp, grid, fa)
    f = action_features(inp, team, fa)
    if explore_return:
        set_explore_return(f, inp)
    return Features(idx, val, global_features(inp, team, fa), relative_action_rows(inp, grid, fa), f)


def encoder_for(net: FactoredQNet, m: MapSpec, team: TeamModel) -> FastEncoderV2:
    """``net``'s compiled encoder for map ``m`` and ``team``: kept on the net, rebuilt for another map or team."""
    enc = getattr(net, "_fast_encoder", None)
    if enc is None or enc.team is not team or (enc.grid.map is not m and enc.grid.map != m):
        enc = FastEncoderV2(CoarseGrid(m, net.pool_cells), team)
        object.__setattr__(net, "_fast_encoder", enc)  # a plain attribute, not a sub-module or buffer
    return enc


def featurize_for(net: FactoredQNet, inp: ObservationInput, team: TeamModel,
                  explore_return: bool = False) -> Features:
    """``net``'s input of one decision; ``explore_return``: the net was trained with that feature."""
    idx, val, g, cells, f = encoder_for(net, inp.map, team)(inp)
    if explore_return:
        set_explore_return(f, inp)
    return Features(idx, val, g, cells, f)


def greedy_action(q: np.ndarray, ok: np.ndarray) -> int:
    """``argmax`` of ``q`` over the allowed options ``ok`` (explore, option 0, is always allowed)."""
    return int(np.argmax(q)) if ok.all() else int(np.argmax(np.where(ok, q, -np.inf)))


def choose_action(learner: Learner, feats: Features, eps: float, rng: np.random.Generator,
                  inp: ObservationInput | None = None) -> int:
    """The behaviour policy over the options the learner's config allows (all, or all but fires with a drop
    in flight): with probability ``eps`` a uniform one, else :func:`behaviour_choice` (Q is computed only
    for a greedy choice). ``inp``: the decision's input, needed by a heuristic behaviour."""
    ok = allowed_options(feats.f, learner.cfg.mask_serviced)
    if rng.random() < eps:
        return int(rng.integers(0, len(ok))) if ok.all() else int(rng.choice(np.flatnonzero(ok)))
    return behaviour_choice(learner, feats, ok, inp)


def behaviour_choice(learner: Learner, feats: Features, ok: np.ndarray, inp: ObservationInput | None) -> int:
    """The behaviour's non-random choice (``TrainConfig.behaviour``): Q's greedy option, or myopic's."""
    if learner.cfg.behaviour == "myopic":
        if inp is None:
            raise ValueError("behaviour 'myopic' needs the decision's ObservationInput")
        return Myopic.choose(inp, ok)
    return greedy_action(learner.q_all(feats), ok)


def _square_map(n_cells: int) -> MapSpec:
    side = math.isqrt(n_cells)
    if side * side != n_cells:
        raise ValueError(f"a {n_cells}-cell map is not square: pass its MapSpec")
    return MapSpec(side, side, 1.0)


def make_net(map_spec: MapSpec | int, cfg: TrainConfig) -> FactoredQNet:
    m = map_spec if isinstance(map_spec, MapSpec) else _square_map(int(map_spec))
    grid = CoarseGrid.for_map(m, cfg.coarse_target_cells)
    return FactoredQNet(m.n_cells, K_MAPS, N_GLOBAL, N_ACTION_FEATURES, cfg.hidden1, cfg.hidden2,
                        n_obs_inputs=grid.n_obs, n_action_rows=grid.n_act, pool_cells=grid.pool)


class ReplayBuffer:
    """Ring buffer of ``(features_i, a_i, B_i, dt_i, features_j, a_j, done)``.

    ``data`` (the items, in slot order; change it only through :meth:`add`), ``pos`` and ``rng`` are the
    buffer's state (pickled into ``train_state.pt``). :meth:`sample_batch` reads from a contiguous copy of what
    the update needs (:class:`policy.arena.Arena`), built from ``data`` on first use and kept up to date by
    :meth:`add`; it is never pickled, so the saved state is the same as before the copy existed (``policy.arena``).
    """

    def __init__(self, capacity: int, seed: int):
        self.capacity = capacity
        self.data: list = []
        self.pos = 0
        self.rng = np.random.default_rng([seed, 31])
        self._arena: Arena | None = None
        self._fresh: list[int] = []  # slots written since the arena was last brought up to date

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in ("_arena", "_fresh")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._arena, self._fresh = None, []

    def __len__(self) -> int:
        return len(self.data)

    def add(self, item) -> None:
        if len(self.data) < self.capacity:
            self.data.append(item)
        else:
            self.data[self.pos] = item
        self._fresh.append(self.pos)
        self.pos = (self.pos + 1) % self.capacity

    def sample_slots(self, n: int) -> np.ndarray:
        """``n`` slots drawn uniformly with replacement (the random stream of :meth:`sample`)."""
        return self.rng.integers(0, len(self.data), n)

    def sample(self, n: int) -> list:
        return [self.data[k] for k in self.sample_slots(n)]

    def sample_batch(self, n: int) -> ReplayBatch:
        """The stacked arrays of :meth:`sample`'s items (the same draw), gathered from the contiguous copy."""
        return self.batch(self.sample_slots(n))

    def batch(self, slots: np.ndarray) -> ReplayBatch:
        """The :class:`ReplayBatch` of the items in ``slots``; the same arrays as ``ReplayBatch.from_items``."""
        if self._arena is None:
            self._arena = Arena(self.capacity)
            self._fresh = list(range(len(self.data)))
        if self._fresh:
            fresh = list(dict.fromkeys(self._fresh))  # a slot written twice: its last item is in data
            self._arena.write(fresh, [self.data[k] for k in fresh])
            self._fresh = []
        (i_idx, i_offs, i_val, i_g, i_cells, i_f, j_idx, j_offs, j_val, j_g, j_cells, j_f, c_offs, b, dt, done,
         a_j) = self._arena.gather(slots)
        return ReplayBatch(x_i=(i_idx, i_offs[:-1], i_val, i_g, i_cells, i_f), b_i=b.astype(np.float32),
                           dt=dt.tolist(), done=done, next_all=(j_idx, j_offs, j_val, j_g, j_cells, j_f, c_offs),
                           a_j=a_j)


@dataclass(frozen=True)
class ReplayBatch:
    """A replay batch, stacked: ``x_i`` the 6 arrays of ``FactoredQNet.forward`` for ``(features_i, a_i)``,
    ``b_i`` (float32), ``dt`` (the items' own values), ``done``, ``next_all`` the next observations with all
    their candidates (the 7 arrays of ``NumpyQ.expected_q_batch``), ``a_j``."""

    x_i: tuple
    b_i: np.ndarray
    dt: list
    done: np.ndarray
    next_all: tuple
    a_j: np.ndarray

    @classmethod
    def from_items(cls, items: list) -> ReplayBatch:
        n = len(items)
        return cls(x_i=_batch_np([(b[0], b[1]) for b in items]),
                   # the float32 roundings of the same numbers as torch.tensor(list, dtype=torch.float32)
                   b_i=np.fromiter((b[2] for b in items), dtype=np.float32, count=n), dt=[b[3] for b in items],
                   done=np.fromiter((b[6] for b in items), dtype=bool, count=n),
                   next_all=_stack_all([b[4] for b in items]),
                   a_j=np.fromiter((b[5] for b in items), dtype=np.int64, count=n))

    def __len__(self) -> int:
        return len(self.dt)

    def next_chosen(self) -> tuple:
        """The 6 ``FactoredQNet.forward`` arrays of ``(features_j, a_j)`` (as ``_batch``)."""
        idx, offs, val, g, cells, f, c_offs = self.next_all
        rows = c_offs[:-1] + self.a_j
        return idx, offs[:-1], val, g, cells[rows], f[rows]


def _batch(pairs: list[tuple[Features, int]]):
    """Stack (features, action) pairs into the tensors of ``FactoredQNet.forward``."""
    return tuple(torch.from_numpy(x) for x in _batch_np(pairs))


def _batch_np(pairs: list[tuple[Features, int]]):
    """The arrays of :func:`_batch`.

    (One ``np.concatenate`` + reshape per part: same arrays as ``np.stack``, less per-item overhead.)
    """
    n = len(pairs)
    feats = [p for p, _ in pairs]
    idx = [p.obs_index for p in feats]
    offs = _offsets(idx)[:-1]
    return (
        np.concatenate(idx),
        offs,
        np.concatenate([p.obs_value for p in feats]),
        np.concatenate([p.g for p in feats]).reshape(n, -1),
        # (B, slots) action rows
        np.concatenate([p.cells[a] for p, a in pairs]).astype(np.int64, copy=False).reshape(n, -1),
        np.concatenate([p.f[a] for p, a in pairs]).reshape(n, -1),
    )


def _offsets(arrays: list[np.ndarray]) -> np.ndarray:
    """``[0, len(a_0), len(a_0) + len(a_1), ...]`` (``len(arrays) + 1`` entries): the starts once concatenated."""
    n = len(arrays)
    offs = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.fromiter(map(len, arrays), dtype=np.int64, count=n), out=offs[1:])
    return offs


def _stack_all(feats: list[Features]):
    """The observations of ``feats`` with ALL their candidates, stacked for ``NumpyQ.expected_q_batch``."""
    idx = [p.obs_index for p in feats]
    f = [p.f for p in feats]
    return (np.concatenate(idx), _offsets(idx), np.concatenate([p.obs_value for p in feats]),
            np.concatenate([p.g for p in feats]).reshape(len(feats), -1), np.concatenate([p.cells for p in feats]),
            np.concatenate(f), _offsets(f))


class Learner:
    """Q network, target network, optimisers and the Eq. 9 update."""

    def __init__(self, map_spec: MapSpec | int, gamma_per_s: float, cfg: TrainConfig):
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.gamma = gamma_per_s
        self.net = make_net(map_spec, cfg)
        self.target = make_net(map_spec, cfg)
        self.target.load_state_dict(self.net.state_dict())
        sparse = [self.net.obs.weight, self.net.act.weight]
        dense = [p for p in self.net.parameters() if all(p is not s for s in sparse)]
        self.opt_sparse = RowSparseAdam(sparse, lr=cfg.lr)  # torch's SparseAdam, bit for bit, faster
        self.opt_dense = torch.optim.Adam(dense, lr=cfg.lr)
        self.steps = 0
        self._np: NumpyQ | None = None
        self._np_target: NumpyQ | None = None
        self.eps = cfg.eps_start  # the current episode's behaviour epsilon (the "expected" target's policy)

    def featurize(self, inp: ObservationInput, team: TeamModel) -> Features:
        return featurize_for(self.net, inp, team, self.cfg.explore_return)

    def q_all(self, feats: Features) -> np.ndarray:
        if self._np is None:
            self._np = NumpyQ(self.net)
        return self._np.q_all(feats.obs_index, feats.obs_value, feats.g, feats.cells, feats.f)

    def _target_np(self) -> NumpyQ:
        if self._np_target is None:
            self._np_target = NumpyQ(self.target)
        return self._np_target

    def expected_target_q(self, feats: Features) -> float:
        """``sum_a pi(a | o_j) Q*(o_j, a)`` under the epsilon-greedy policy over the allowed options.

        The readable form of one item; the update uses :meth:`expected_targets` (the same numbers, bit for bit)."""
        q = self._target_np().q_all(feats.obs_index, feats.obs_value, feats.g, feats.cells, feats.f).astype(np.float64)
        ok = allowed_options(feats.f, self.cfg.mask_serviced)
        qa = q[ok]
        return float((1.0 - self.eps) * qa.max() + self.eps * qa.mean())

    def expected_targets(self, feats: list[Features], done: np.ndarray) -> np.ndarray:
        """:meth:`expected_target_q` of every ``feats[k]`` (0.0 where ``done[k]``), float64, in one compiled call."""
        return self._expected_targets_stacked(_stack_all(feats), done)

    def _expected_targets_stacked(self, stacked: tuple, done: np.ndarray) -> np.ndarray:
        return self._target_np().expected_q_batch(*stacked, done, self.eps,
                                                  SERVICED_COLUMN if self.cfg.mask_serviced else -1)

    def loss_on(self, batch: list | ReplayBatch) -> torch.Tensor:
        """The Eq. 9 loss of a batch: replay items, or their :class:`ReplayBatch` (``ReplayBuffer.sample_batch``)."""
        rb = batch if isinstance(batch, ReplayBatch) else ReplayBatch.from_items(batch)
        n = len(rb)
        x_i = [torch.from_numpy(x) for x in rb.x_i]
        b_i = torch.from_numpy(rb.b_i)
        disc = torch.from_numpy(np.fromiter((0.0 if d else self.gamma ** t for d, t in zip(rb.done.tolist(), rb.dt)),
                                            dtype=np.float32, count=n))
        with torch.no_grad():
            if self.cfg.target == "expected":
                q_j = torch.from_numpy(self._expected_targets_stacked(rb.next_all, rb.done).astype(np.float32))
            else:
                q_j = self.target(*(torch.from_numpy(x) for x in rb.next_chosen()))
            y = b_i + disc * q_j
        return torch.mean((self.net(*x_i) - y) ** 2)

    def set_learning_rate(self, lr: float) -> None:
        for opt in (self.opt_sparse, self.opt_dense):
            for group in opt.param_groups:
                group["lr"] = lr

    def update(self, batch: list | ReplayBatch) -> float:
        loss = self.loss_on(batch)
        self.opt_sparse.zero_grad()
        self.opt_dense.zero_grad()
        loss.backward()
        self.opt_sparse.step()
        self.opt_dense.step()
        self.steps += 1
        self._np = None
        if self.steps % self.cfg.target_update_interval == 0:
            self.target.load_state_dict(self.net.state_dict())
            self._np_target = None
        return float(loss.detach())
