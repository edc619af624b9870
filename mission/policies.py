"""Resolve ``--policy``: ``policy.load_policy`` when the policy package provides it.

Until it does, two baselines are built in so the ground station flies (the paper's, Sec. VI):
``myopic`` (exploit a fire this scout found until it is out, else explore) and ``egreedy:EPS``
(exploit a uniformly chosen known fire with probability EPS, else explore). ``sartsa`` then
falls back to ``myopic`` with a warning.
"""

from __future__ import annotations

import sys

__all__ = ["PolicySpecError", "resolve_policy"]


class PolicySpecError(ValueError):
    """A bad ``--policy`` value or checkpoint."""


class _Myopic:
    name = "myopic"

    def act(self, inp, rng) -> int:
        mine = [i for i, f in enumerate(inp.fires, start=1) if f.found_by == inp.agent_index]
        return mine[0] if mine else 0


class _EGreedy:
    def __init__(self, eps: float):
        self.eps = eps
        self.name = f"egreedy:{eps:g}"

    def act(self, inp, rng) -> int:
        if inp.fires and rng.random() < self.eps:
            return 1 + int(rng.integers(len(inp.fires)))
        return 0


def _builtin(spec: str):
    if spec == "myopic":
        return _Myopic()
    if spec.startswith("egreedy:"):
        try:
            eps = float(spec.split(":", 1)[1])
        except ValueError:
            raise PolicySpecError(f"--policy {spec!r}: EPS must be a number in [0, 1]") from None
        if not 0.0 <= eps <= 1.0:
            raise PolicySpecError(f"--policy {spec!r}: EPS must lie in [0, 1]")
        return _EGreedy(eps)
    return None


def resolve_policy(spec: str, scenario):
    """A policy object with ``act(inp, rng) -> int`` and ``name``; :class:`PolicySpecError` if bad."""
    try:
        from policy import PolicyError, load_policy
    except ImportError:
        load_policy = None
    if load_policy is not None:
        try:
            pol = load_policy(spec, scenario)
        except PolicyError as exc:
            raise PolicySpecError(str(exc)) from None
        if not hasattr(pol, "name"):
            try:
                pol.name = spec
            except AttributeError:
                pass
        return pol
    pol = _builtin(spec)
    if pol is not None:
        return pol
    if spec == "sartsa":
        print("warning: policy.load_policy is not available yet; flying the myopic baseline instead of sartsa",
              file=sys.stderr)
        return _Myopic()
    raise PolicySpecError(f"--policy {spec!r}: expected sartsa, myopic, egreedy:EPS or a checkpoint file "
                          "(checkpoints need policy.load_policy)")
