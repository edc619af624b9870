"""The ``gated`` policy: masked myopic, changed only where a learnt Q is confident (issue 14).

``GatedPolicy(net_policy, delta_points)`` flies :class:`~policy.baselines.MaskedMyopic`'s choice
(myopic among the options the net allows: no fire with a drop in flight) and takes the net's greedy
option instead only where the net's Q puts it more than ``delta_points`` reward points (Q is in
units of 100 points) above myopic's choice. ``delta_points = 0`` is the net's greedy policy; a very
large one is masked myopic. The net is one trained on myopic's own behaviour
(``policy.train --behaviour myopic``), so its Q is that of (noisy) masked myopic, and a change is one
step of policy improvement over it, taken only where the estimated gain clears the gate.

Shipped: ``checkpoints/gated_<scenario>.pt`` (the net, its meta's ``gate.delta_points``), chosen and
tested by the pre-registered experiment in docs/results/issue14/improve_myopic/: on the 100 test
worlds it scored above myopic by 0.70 (SE 0.30) points, but that gain is the mask's (masked myopic
alone: +1.01, SE 0.32); the gate changed 0.25 % of the decisions, and those changes moved the score
by -0.31 (SE 0.20) against masked myopic.
"""

from __future__ import annotations

import numpy as np

from .baselines import Myopic
from .encoding import ObservationInput
from .sartsa import greedy_action

__all__ = ["GatedPolicy"]


class GatedPolicy:
    def __init__(self, net_policy, delta_points: float, name: str = "gated"):
        if not delta_points >= 0.0:
            raise ValueError(f"the gate must be >= 0 reward points, got {delta_points}")
        self.net, self.delta_points, self.name = net_policy, float(delta_points), name
        self._delta_q = self.delta_points / 100.0
        self.last_q_values: np.ndarray | None = None
        self.decisions = self.changed = 0  # how often the net overruled masked myopic

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        q = self.net.q_values(inp)
        self.last_q_values = q  # published with each decision, as for the sartsa policy
        ok = self.net.last_allowed()
        base = Myopic.choose(inp, ok)
        best = greedy_action(q, ok)
        self.decisions += 1
        if q[best] - q[base] > self._delta_q:
            self.changed += 1
            return best
        return base
