"""What the ground station uses: ``load_policy(spec, scenario).act(inp, rng) -> int``.

``spec`` is ``"sartsa"`` (the shipped checkpoint ``checkpoints/sartsa_<scenario name>.pt`` when
there is one for this scenario, else the paper scenario's; the map size must match), a checkpoint path,
``"myopic"``, ``"myopic-masked"`` (myopic that never picks a fire with a drop in flight), ``"egreedy:EPS"``,
``"coop"`` (our cooperative T_UB-aware heuristic), or ``"gated"`` (masked myopic overruled by a learnt Q
where it is confident: :mod:`policy.gated`; the shipped ``checkpoints/gated_<scenario name>.pt`` and its
gate, or ``gated:CHECKPOINT[:DELTA]``). A missing
or unreadable checkpoint raises :class:`PolicyError` naming the path, and so does a checkpoint of
an experiment that was removed after git tag ``experiments-round3`` (encoders ``landscape-v1`` and
``coarse-relative-v3``, credit modes ``split`` and ``finder``): run those from that tag.
"""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import torch

from .durations import TeamModel
from .encoding import (
    _TIME_SCALE_S,
    SERVICED_COLUMN,
    TRAVEL_COLUMN,
    KnownFire,
    MapSpec,
    ObservationInput,
    TankerInfo,
    allowed_options,
    set_explore_return,
)
from .qnet import FactoredQNet, NumpyQ, _q_all_kernel
from .relative import _NO_PLANNER, ENCODER, FastEncoderV2, _encode_v2
from .sartsa import CREDITS, Features, encoder_for, greedy_action

__all__ = ["PolicyError", "SartsaPolicy", "load_policy", "shipped_checkpoint", "save_checkpoint", "load_checkpoint",
           "DEFAULT_CHECKPOINT", "CHECKPOINT_DIR", "POLICY_NAMES"]

CHECKPOINT_DIR = Path(__file__).with_name("checkpoints")
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "sartsa_paper_v1.pt"
POLICY_NAMES = ("sartsa", "myopic", "myopic-masked", "egreedy:EPS", "coop", "gated", "gated:CHECKPOINT[:DELTA]",
                "<checkpoint path>")
_FORMAT = "firefight-policy/sartsa-v1"
_EXPERIMENTS_TAG = "experiments-round3"  # the git tag that still has the removed encoders and credit modes


class PolicyError(RuntimeError):
    """A policy spec or checkpoint is wrong; the message names it."""


def save_checkpoint(path: Path, net: FactoredQNet, meta: dict) -> None:
    """Weights (embedding tables as float16 to keep the file small) plus the run's config."""
    sd = {}
    for k, v in net.state_dict().items():
        sd[k] = v.detach().to(torch.float16) if k in ("obs.weight", "act.weight") else v.detach().clone()
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": _FORMAT, "arch": net.arch(), "state_dict": sd, "meta": meta}, path)


def load_checkpoint(path: str | Path) -> tuple[FactoredQNet, dict]:
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"checkpoint {path} not found")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(ck, dict) or ck.get("format") != _FORMAT:
            raise PolicyError(f"checkpoint {path} is not a {_FORMAT} file")
        _check_not_removed(path, ck)
        net = FactoredQNet(**ck["arch"])
        net.load_state_dict({k: v.float() for k, v in ck["state_dict"].items()})
        bad = [k for k, v in net.state_dict().items() if not torch.isfinite(v).all()]
        if bad:  # a flipped bit in a stored tensor: the policy would act on NaN Q values
            raise PolicyError(f"checkpoint {path} has non-finite weights in {', '.join(bad)} (corrupt file?)")
    except PolicyError:
        raise
    except Exception as exc:  # torch raises many types for truncated/corrupt files
        raise PolicyError(f"checkpoint {path} cannot be read: {type(exc).__name__}: {exc}") from None
    return net, ck.get("meta", {})


def _check_not_removed(path: Path, ck: dict) -> None:
    """A checkpoint of a removed experiment: say which, and where it still runs."""
    encoder = ck["arch"].get("encoder", "landscape-v1")  # round-1 checkpoints predate the field
    if encoder != ENCODER:
        raise PolicyError(f"checkpoint {path} uses encoder {encoder!r}, which was removed (this version has only "
                          f"{ENCODER!r}); run it from git tag {_EXPERIMENTS_TAG}")
    credit = ck.get("meta", {}).get("train_config", {}).get("credit", "team")  # before the option: team rewards
    if credit not in CREDITS:
        raise PolicyError(f"checkpoint {path} was trained with credit {credit!r}, which was removed (this version "
                          f"has {', '.join(CREDITS)}); run it from git tag {_EXPERIMENTS_TAG}")


class SartsaPolicy:
    """Greedy policy of a trained Q network: ``argmax_a Q(o, a)`` over the l + 1 options."""

    def __init__(self, net: FactoredQNet, team: TeamModel, meta: dict | None = None, name: str = "sartsa"):
        self.net, self.team, self.meta, self.name = net, team, meta or {}, name
        # A checkpoint trained before issue 14 (its env_config has no planner dispatch) saw the
        # point-mass service feature: give it tankers without a pose, wherever it runs.
        env = self.meta.get("env_config")
        self.planner_features = env is None or env.get("dispatch") == "planner"
        # the learner's options it was trained with (issue 14's ablation; absent = off, as before them)
        tc = self.meta.get("train_config", {})
        self.mask_serviced = bool(tc.get("mask_serviced", False))
        self.explore_return = bool(tc.get("explore_return", False))
        self._q = NumpyQ(net)
        q = self._q  # the weights, as act's compiled call takes them
        self._weights = (q.w_obs, q.w_act, q.w_g, q.b1, q.w_f, q.w2, q.b2, q.w3, q.b3)
        self.n_cells = net.n_cells
        self.last_q_values: np.ndarray | None = None
        self._last_parts: tuple | None = None  # the last input's (obs_index, obs_value, g, cells, f)
        self._last_record: Features | None = None  # the same as a Features, built when asked for
        # the encoder q_values uses, the map it was checked for (by identity: the mission and the
        # environment pass one MapSpec object), and whether that map needs the n_obs guard
        self._enc: FastEncoderV2 | None = None
        self._enc_map: MapSpec | None = None
        self._check_n_obs = False
        self._warm_up()

    @property
    def _last_features(self) -> Features | None:
        """The last :meth:`q_values` input's network input (a :class:`policy.sartsa.Features`)."""
        if self._last_record is None and self._last_parts is not None:
            self._last_record = Features(*self._last_parts)
        return self._last_record

    def _warm_up(self) -> None:
        """One decision on a made-up input, so that numba loads (or compiles) the encoder and Q kernels now,
        at load time, and not inside the mission's first decision (measured: ~0.45 s on that one decision)."""
        side = int(round(self.n_cells ** 0.5))
        m = MapSpec(side, self.n_cells // max(side, 1), 10.0)
        # a tanker with a pose (if the net was trained with one), so the planner's compiled Dubins
        # bound loads too (measured: ~15 ms on the first real decision without it)
        heading = 0.5 if self.planner_features else None
        inp = ObservationInput(0.0, m, (KnownFire(0, 5.0, 5.0, 100.0, 1.0, 0, False, 0),), ((0.0, 0.0),),
                               (TankerInfo(-300.0, -100.0, 0.0, 1, heading_rad=heading, battery_left_s=3000.0),), 0)
        try:
            self.q_values(inp)  # the encoder and Q kernels (``q_values``: policy.gated)
            self.act(inp, np.random.default_rng(0))  # act's one compiled call
        except PolicyError:  # a non-square map: the first real decision compiles instead
            pass
        self.last_q_values = None  # (as before any decision)

    def _bind(self, m: MapSpec) -> FastEncoderV2:
        """Check map ``m`` and get the net's encoder for it (``sartsa.encoder_for``); remember both."""
        if m.n_cells != self.n_cells:
            raise PolicyError(f"policy was trained on {self.n_cells} cells, the map has {m.n_cells}")
        enc = encoder_for(self.net, m, self.team)
        # every index is < the encoder's n_obs (policy.relative): look only when the net has fewer inputs
        self._enc, self._enc_map, self._check_n_obs = enc, m, enc.n_obs > self.net.n_obs
        return enc

    def _encoder(self, inp: ObservationInput) -> FastEncoderV2:
        """The encoder bound to ``inp.map`` (:meth:`_bind` again only for another map, team or encoder)."""
        enc = self._enc
        if inp.map is not self._enc_map or enc.team is not self.team or self.net._fast_encoder is not enc:
            enc = self._bind(inp.map)
        return enc

    def q_values(self, inp: ObservationInput) -> np.ndarray:
        # The same numbers as ``featurize_for`` + ``NumpyQ.q_all`` with the checks below done once per map
        # (``_bind``), the Features record built only when asked for (``_last_features``), and a net trained
        # without the planner's pose reading the tankers as if their headings were None (the encoder's
        # ``pose=False``) instead of copying them (``dataclasses.replace``); every Q value bit the same
        # (benchmarks/policy_ab5.py, benchmarks/policy_record_decisions.py).
        enc = self._encoder(inp)
        parts = enc(inp, self.planner_features)
        self._last_parts, self._last_record = parts, None
        if self.explore_return:
            set_explore_return(parts[4], inp)
        idx = parts[0]
        if self._check_n_obs and len(idx) and int(idx.max()) >= self.net.n_obs:  # same cell count, other shape
            raise PolicyError(f"policy's {self.net.encoder} input has {self.net.n_obs} entries; this map needs more")
        return self._q.q_all(*parts)

    def last_allowed(self) -> np.ndarray:
        """Which options of the last :meth:`q_values` input this policy may choose (its mask, if trained with one)."""
        return allowed_options(self._last_parts[4], self.mask_serviced)

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        # One compiled call (``_act_kernel``): the encoder's kernel, the explore-return feature, Q of all
        # candidates and the (masked) argmax, the same numbers as ``q_values`` + ``argmax`` over the allowed
        # options. With q_values' once-per-map checks: 28-29 -> 21.5-22 us per decision of the shipped paper
        # net (benchmarks/policy_ab5.py, CPU time), every action and Q bit the same. The rare input whose
        # planner bound needs the heading search, and a map that needs the n_obs guard, take that path instead.
        enc = self._encoder(inp)
        if not self._check_n_obs:
            a, sc, tk, planner = enc.rows(inp, self.planner_features)
            explore_return = self.explore_return
            *parts, n_search, q, choice = _act_kernel(
                a, sc, tk, inp.agent_index, float(inp.t_s), float(inp.explore_progress), enc.fconst, enc.iconst,
                enc.pconst if planner else _NO_PLANNER, planner, explore_return,
                float(inp.explore_return_s) if explore_return else 0.0,
                SERVICED_COLUMN if self.mask_serviced else -1, *self._weights)
            if not n_search:
                self._last_parts, self._last_record = parts, None
                self.last_q_values = q  # the ground station publishes these with each decision
                return choice
        q = self.q_values(inp)
        self.last_q_values = q
        f = self._last_parts[4]
        if not self.mask_serviced or not np.count_nonzero(f[1:, SERVICED_COLUMN]):
            return int(q.argmax())  # nothing masked
        return greedy_action(q, allowed_options(f, True))


@numba.njit(cache=True)
def _act_kernel(a, sc, tk, me, t, progress, fc, ic, pc, planner, explore_return, explore_return_s, mask_column,
                w_obs, w_act, w_g, b1, w_f, w2, b2, w3, b3):
    """:meth:`SartsaPolicy.act` in one compiled call: ``policy.relative._encode_v2`` (its outputs), then, unless it
    asks for the heading search (``n_search > 0``: returns Q empty and choice -1), ``set_explore_return``'s
    feature (``min(s, 3600) / 100`` as float32, Python's ``min``), ``NumpyQ.q_all`` (the same compiled
    kernel) and the option ``ndarray.argmax`` picks among the allowed ones (``mask_column >= 0``: those with
    ``f[c, mask_column] == 0``, and explore): the first maximum, or the first NaN, as numpy's argmax of
    ``np.where(ok, q, -inf)`` (a masked option, -inf there, never beats option 0)."""
    idx, val, g, rows, f, n_search = _encode_v2(a, sc, tk, me, t, progress, fc, ic, pc, planner)
    if n_search:
        return idx, val, g, rows, f, n_search, np.empty(0, dtype=np.float32), -1
    if explore_return:
        x = 3600.0 if 3600.0 < explore_return_s else explore_return_s
        f[0, TRAVEL_COLUMN] = np.float32(x / _TIME_SCALE_S)
    q = _q_all_kernel(idx, val, g, rows, f, w_obs, w_act, w_g, b1, w_f, w2, b2, w3, b3)
    best = 0
    top = q[0]
    if not np.isnan(top):
        for c in range(1, q.shape[0]):
            if mask_column >= 0 and f[c, mask_column] != 0.0:
                continue
            v = q[c]
            if not v <= top:  # larger, or NaN (numpy's argmax: the first NaN wins)
                best = c
                top = v
                if np.isnan(v):
                    break
    return idx, val, g, rows, f, n_search, q, best


def shipped_checkpoint(scenario) -> Path:
    """The file ``"sartsa"`` names for ``scenario``: ``checkpoints/sartsa_<name>.pt``, else the default."""
    own = CHECKPOINT_DIR / f"sartsa_{scenario.name}.pt"
    return own if own.is_file() else DEFAULT_CHECKPOINT


def load_policy(spec: str, scenario):
    """Build the policy named by ``spec`` for ``scenario`` (see the module docstring)."""
    from .baselines import CoopGreedy, EpsilonGreedy, MaskedMyopic, Myopic

    team = TeamModel.from_scenario(scenario)
    s = spec.strip()
    if s == "myopic":
        return Myopic()
    if s == "myopic-masked":
        return MaskedMyopic()
    if s == "gated" or s.startswith("gated:"):
        return _gated(s, scenario, team)
    if s == "coop":
        return CoopGreedy(team)
    if s.startswith("egreedy:"):
        try:
            return EpsilonGreedy(float(s.split(":", 1)[1]))
        except ValueError as exc:
            raise PolicyError(f"bad policy spec {spec!r}: {exc}") from None
    if s == "sartsa":
        path = shipped_checkpoint(scenario)
    elif s.endswith(".pt") or "/" in s or Path(s).exists():
        path = Path(s)
    else:
        raise PolicyError(f"unknown policy {spec!r}; choose from {', '.join(POLICY_NAMES)}")
    return _sartsa(path, scenario, team, "sartsa" if s == "sartsa" else Path(s).stem)


def _sartsa(path: Path, scenario, team: TeamModel, name: str) -> SartsaPolicy:
    net, meta = load_checkpoint(path)
    cells = scenario.map.width_cells * scenario.map.height_cells
    if net.n_cells != cells:
        shipped = ", ".join(sorted(p.name for p in CHECKPOINT_DIR.glob("*.pt")))
        raise PolicyError(f"checkpoint {path} was trained on a {net.n_cells}-cell map; scenario "
                          f"{scenario.name!r} has {cells} cells (shipped checkpoints: {shipped}; train one with "
                          f"python -m policy.train --scenario {scenario.name} --out DIR)")
    return SartsaPolicy(net, team, meta, name=name)


def _gated(spec: str, scenario, team: TeamModel):
    """``gated`` (the scenario's shipped gated net and gate), ``gated:CHECKPOINT`` (its recorded gate) or
    ``gated:CHECKPOINT:DELTA`` (DELTA reward points)."""
    from .gated import GatedPolicy

    parts = spec.split(":")
    if len(parts) > 3 or (len(parts) > 1 and not parts[1]):
        raise PolicyError(f"bad policy spec {spec!r}: use gated, gated:CHECKPOINT or gated:CHECKPOINT:DELTA")
    if len(parts) == 1:
        path = CHECKPOINT_DIR / f"gated_{scenario.name}.pt"
        if not path.is_file():
            have = ", ".join(sorted(p.stem.removeprefix("gated_") for p in CHECKPOINT_DIR.glob("gated_*.pt")))
            raise PolicyError(f"no gated policy is shipped for scenario {scenario.name!r} (shipped for: {have}); "
                              "use gated:CHECKPOINT:DELTA with a net trained by python -m policy.train "
                              "--behaviour myopic")
    else:
        path = Path(parts[1])
    net = _sartsa(path, scenario, team, path.stem)
    if len(parts) == 3:
        try:
            delta = float(parts[2])
        except ValueError:
            raise PolicyError(f"bad policy spec {spec!r}: the gate {parts[2]!r} is not a number") from None
    else:
        delta = net.meta.get("gate", {}).get("delta_points")
        if delta is None:
            raise PolicyError(f"checkpoint {path} records no gate; give one: gated:{path}:DELTA")
    try:
        return GatedPolicy(net, float(delta), name="gated" if len(parts) == 1 else spec)
    except ValueError as exc:
        raise PolicyError(f"bad policy spec {spec!r}: {exc}") from None


