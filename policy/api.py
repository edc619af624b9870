"""What the ground station uses: ``load_policy(spec, scenario).act(inp, rng) -> int``.

``spec`` is ``"sartsa"`` (the shipped checkpoint for the paper scenario), a checkpoint path,
``"myopic"``, ``"egreedy:EPS"`` or ``"coop"`` (our cooperative T_UB-aware heuristic). A missing
or unreadable checkpoint raises :class:`PolicyError` naming the path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .durations import TeamModel
from .encoding import ObservationInput
from .qnet import FactoredQNet, NumpyQ

__all__ = ["PolicyError", "SartsaPolicy", "load_policy", "save_checkpoint", "load_checkpoint",
           "DEFAULT_CHECKPOINT", "POLICY_NAMES"]

DEFAULT_CHECKPOINT = Path(__file__).with_name("checkpoints") / "sartsa_paper.pt"
POLICY_NAMES = ("sartsa", "myopic", "egreedy:EPS", "coop", "<checkpoint path>")
_FORMAT = "firefight-policy/sartsa-v1"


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
        net = FactoredQNet(**ck["arch"])
        net.load_state_dict({k: v.float() for k, v in ck["state_dict"].items()})
    except PolicyError:
        raise
    except Exception as exc:  # torch raises many types for truncated/corrupt files
        raise PolicyError(f"checkpoint {path} cannot be read: {type(exc).__name__}: {exc}") from None
    return net, ck.get("meta", {})


class SartsaPolicy:
    """Greedy policy of a trained Q network: ``argmax_a Q(o, a)`` over the l + 1 options."""

    def __init__(self, net: FactoredQNet, team: TeamModel, meta: dict | None = None, name: str = "sartsa"):
        self.net, self.team, self.meta, self.name = net, team, meta or {}, name
        self._q = NumpyQ(net)
        self.n_cells = net.n_cells

    def q_values(self, inp: ObservationInput) -> np.ndarray:
        from .sartsa import featurize

        if inp.map.n_cells != self.n_cells:
            raise PolicyError(f"policy was trained on {self.n_cells} cells, the map has {inp.map.n_cells}")
        f = featurize(inp, self.team)
        return self._q.q_all(f.obs_index, f.obs_value, f.g, f.cells, f.f)

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        return int(np.argmax(self.q_values(inp)))


def load_policy(spec: str, scenario):
    """Build the policy named by ``spec`` for ``scenario`` (see the module docstring)."""
    from .baselines import CoopGreedy, EpsilonGreedy, Myopic

    team = TeamModel.from_scenario(scenario)
    s = spec.strip()
    if s == "myopic":
        return Myopic()
    if s == "coop":
        return CoopGreedy(team)
    if s.startswith("egreedy:"):
        try:
            return EpsilonGreedy(float(s.split(":", 1)[1]))
        except ValueError as exc:
            raise PolicyError(f"bad policy spec {spec!r}: {exc}") from None
    if s == "sartsa":
        path = DEFAULT_CHECKPOINT
    elif s.endswith(".pt") or "/" in s or Path(s).exists():
        path = Path(s)
    else:
        raise PolicyError(f"unknown policy {spec!r}; choose from {', '.join(POLICY_NAMES)}")
    net, meta = load_checkpoint(path)
    cells = scenario.map.width_cells * scenario.map.height_cells
    if net.n_cells != cells:
        raise PolicyError(f"checkpoint {path} was trained on a {net.n_cells}-cell map; "
                          f"scenario {scenario.name!r} has {cells} cells")
    return SartsaPolicy(net, team, meta, name="sartsa" if s == "sartsa" else Path(s).stem)


