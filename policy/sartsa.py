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
action are encoded by ``TrainConfig.encoder`` (default ``coarse-relative-v2``, ``policy.relative``:
coarse + scout-centred maps; ``landscape-v1`` = the full-grid maps of round 1). A checkpoint's
``arch.encoder`` decides how it is fed (``featurize_for``), so v1 checkpoints keep working.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from .durations import TeamModel
from .encoding import (
    K_MAPS,
    N_ACTION_FEATURES,
    N_GLOBAL,
    MapSpec,
    ObservationInput,
    action_cells,
    action_features,
    encode_observation,
    fire_arrays,
    global_features,
)
from .qnet import FactoredQNet, NumpyQ
from .relative import (
    COARSE_ENCODERS,
    ENCODER_V1,
    ENCODER_V2,
    ENCODER_V3,
    ENCODERS,
    CoarseGrid,
    FastEncoderV2,
    other_scout_travel,
    relative_action_rows,
    relative_observation,
)

__all__ = ["TrainConfig", "Features", "featurize", "featurize_reference", "featurize_for", "make_net", "ReplayBuffer",
           "Learner",
           "REWARD_SCALE", "ENCODER_V1", "ENCODER_V2", "ENCODER_V3"]

REWARD_SCALE = 0.01
CREDITS = ("team", "own", "split", "finder")


@dataclass(frozen=True)
class TrainConfig:
    episodes: int = 6000
    seed: int = 0
    lr: float = 1e-3
    lr_end: float | None = None  # None: constant lr (paper); else linear decay from lr to lr_end over the run
    gamma_unit: float = 0.999  # per paper time unit; gamma_per_s comes from the scenario
    # None: learn with the scenario's gamma_per_s (the evaluation's); else a shorter learning horizon (per second)
    train_gamma_per_s: float | None = None
    # Guided behaviour (off by default): with probability guide_probability(ep) the behaviour action is the guide
    # heuristic's ("myopic" or "coop") instead of the epsilon-greedy one; SARSA bootstraps on the action taken
    guide: str = ""
    guide_start: float = 0.5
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
    encoder: str = ENCODER_V2  # "landscape-v1" = full-grid maps (the 2000-episode run), see policy.relative
    coarse_target_cells: int = 20  # v2: the coarse grid has about this many cells per side
    # Whose rewards enter scout i's buffer B_i. "team": every team reward (the paper's Eq. 8); "own" (default since
    # round 3, docs/POLICY.md "Credit assignment"): only the rewards of drops scout i ordered; "split": half of each
    # reward to the scout that ordered the drop, half to the scout that found the fire; "finder": all of it to the
    # finder (a spot nobody had seen goes to the drop's scout in split and finder). Evaluation is always the team's.
    credit: str = "own"

    def __post_init__(self):
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {ENCODERS}, got {self.encoder!r}")
        if self.credit not in CREDITS:
            raise ValueError(f"credit must be one of {CREDITS}, got {self.credit!r}")
        if self.guide not in ("", "myopic", "coop"):
            raise ValueError(f"guide must be myopic or coop (or empty), got {self.guide!r}")

    def guide_probability(self, episode: int) -> float:
        """Share of behaviour decisions taken by the guide heuristic (decays with epsilon)."""
        if not self.guide:
            return 0.0
        n = max(self.episodes * self.eps_decay_fraction, 1.0)
        return self.guide_start * max(1.0 - episode / n, 0.0)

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
    cells: np.ndarray  # (l + 1,)
    f: np.ndarray  # (l + 1, N_ACTION_FEATURES)


def _n_features(encoder: str) -> int:
    return N_ACTION_FEATURES + 1 if encoder == ENCODER_V3 else N_ACTION_FEATURES


def featurize(inp: ObservationInput, team: TeamModel, encoder: str = ENCODER_V1, pool: int = 1) -> Features:
    """The network input of one decision for ``encoder`` (v2/v3 need the coarse grid's ``pool``)."""
    if encoder in COARSE_ENCODERS:  # the hot paths (acting, training) keep one encoder per net: featurize_for
        return Features(*FastEncoderV2(CoarseGrid(inp.map, pool), team, _n_features(encoder))(inp))
    return featurize_reference(inp, team, encoder, pool)


def featurize_reference(inp: ObservationInput, team: TeamModel, encoder: str = ENCODER_V1, pool: int = 1) -> Features:
    """Same as :func:`featurize`, built from the readable per-part encoders (the tests' reference)."""
    fa = fire_arrays(inp)
    g, f = global_features(inp, team, fa), action_features(inp, team, fa)
    if encoder in COARSE_ENCODERS:
        grid = CoarseGrid(inp.map, pool)
        idx, val = relative_observation(inp, grid, fa)
        if encoder == ENCODER_V3:
            extra = np.concatenate([[0.0], other_scout_travel(inp, team, fa)]).astype(np.float32)
            f = np.concatenate([f, extra[:, None]], axis=1)
        return Features(idx, val, g, relative_action_rows(inp, grid, fa), f)
    so = encode_observation(inp, fa)
    return Features(so.index, so.value, g, action_cells(inp, fa), f)


def featurize_for(net: FactoredQNet, inp: ObservationInput, team: TeamModel) -> Features:
    if net.encoder in COARSE_ENCODERS:
        enc = getattr(net, "_fast_encoder", None)
        if enc is None or enc.team is not team or enc.grid.map != inp.map:
            enc = FastEncoderV2(CoarseGrid(inp.map, net.pool_cells), team, net.n_action_features)
            object.__setattr__(net, "_fast_encoder", enc)  # a plain attribute, not a sub-module or buffer
        return Features(*enc(inp))
    return featurize(inp, team, net.encoder, net.pool_cells)


def _square_map(n_cells: int) -> MapSpec:
    side = math.isqrt(n_cells)
    if side * side != n_cells:
        raise ValueError(f"a {n_cells}-cell map is not square: pass its MapSpec")
    return MapSpec(side, side, 1.0)


def make_net(map_spec: MapSpec | int, cfg: TrainConfig) -> FactoredQNet:
    m = map_spec if isinstance(map_spec, MapSpec) else _square_map(int(map_spec))
    if cfg.encoder == ENCODER_V1:
        return FactoredQNet(m.n_cells, K_MAPS, N_GLOBAL, N_ACTION_FEATURES, cfg.hidden1, cfg.hidden2)
    grid = CoarseGrid.for_map(m, cfg.coarse_target_cells)
    return FactoredQNet(m.n_cells, K_MAPS, N_GLOBAL, _n_features(cfg.encoder), cfg.hidden1, cfg.hidden2,
                        encoder=cfg.encoder, n_obs_inputs=grid.n_obs, n_action_rows=grid.n_act, action_slots=2,
                        pool_cells=grid.pool)


class ReplayBuffer:
    """Ring buffer of ``(features_i, a_i, B_i, dt_i, features_j, a_j, done)``."""

    def __init__(self, capacity: int, seed: int):
        self.capacity = capacity
        self.data: list = []
        self.pos = 0
        self.rng = np.random.default_rng([seed, 31])

    def __len__(self) -> int:
        return len(self.data)

    def add(self, item) -> None:
        if len(self.data) < self.capacity:
            self.data.append(item)
        else:
            self.data[self.pos] = item
        self.pos = (self.pos + 1) % self.capacity

    def sample(self, n: int) -> list:
        return [self.data[k] for k in self.rng.integers(0, len(self.data), n)]


def _batch(pairs: list[tuple[Features, int]]):
    """Stack (features, action) pairs into the tensors of ``FactoredQNet.forward``."""
    idx = [p.obs_index for p, _ in pairs]
    lens = np.fromiter((len(i) for i in idx), dtype=np.int64, count=len(idx))
    offs = np.concatenate([[0], np.cumsum(lens)[:-1]])
    return (
        torch.from_numpy(np.concatenate(idx)),
        torch.from_numpy(offs),
        torch.from_numpy(np.concatenate([p.obs_value for p, _ in pairs])),
        torch.from_numpy(np.stack([p.g for p, _ in pairs])),
        torch.from_numpy(np.array([p.cells[a] for p, a in pairs], dtype=np.int64)),  # (B,) or (B, slots)
        torch.from_numpy(np.stack([p.f[a] for p, a in pairs])),
    )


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
        self.opt_sparse = torch.optim.SparseAdam(sparse, lr=cfg.lr)
        self.opt_dense = torch.optim.Adam(dense, lr=cfg.lr)
        self.steps = 0
        self._np: NumpyQ | None = None

    def featurize(self, inp: ObservationInput, team: TeamModel) -> Features:
        return featurize_for(self.net, inp, team)

    def q_all(self, feats: Features) -> np.ndarray:
        if self._np is None:
            self._np = NumpyQ(self.net)
        return self._np.q_all(feats.obs_index, feats.obs_value, feats.g, feats.cells, feats.f)

    def loss_on(self, batch: list) -> torch.Tensor:
        x_i = _batch([(b[0], b[1]) for b in batch])
        x_j = _batch([(b[4], b[5]) for b in batch])
        b_i = torch.tensor([b[2] for b in batch], dtype=torch.float32)
        disc = torch.tensor([0.0 if b[6] else self.gamma ** b[3] for b in batch], dtype=torch.float32)
        with torch.no_grad():
            y = b_i + disc * self.target(*x_j)
        return torch.mean((self.net(*x_i) - y) ** 2)

    def set_learning_rate(self, lr: float) -> None:
        for opt in (self.opt_sparse, self.opt_dense):
            for group in opt.param_groups:
                group["lr"] = lr

    def update(self, batch: list) -> float:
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
        return float(loss.detach())


def config_from_dict(d: dict) -> TrainConfig:
    names = {f.name for f in dataclasses.fields(TrainConfig)}
    return TrainConfig(**{k: v for k, v in d.items() if k in names})


def discount(gamma: float, dt: float) -> float:
    return math.pow(gamma, dt)
