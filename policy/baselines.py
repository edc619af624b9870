"""Heuristic policies (paper Sec. VI-A) and our own stronger one.

All take the same plain-data :class:`~policy.encoding.ObservationInput` as the learned policy.

* ``EpsilonGreedy(eps)``: with probability eps exploit a uniformly chosen known fire, otherwise
  explore; with no known fire, explore (eps = 1: "only explore when there is nothing to exploit").
* ``Myopic``: exploit the fires this scout found itself (oldest first) until they are out, then
  explore; no cooperation.
* ``MaskedMyopic`` ("myopic-masked", ours): the same, but never a fire with a drop in flight (it waits
  for that drop's outcome by exploring). On `paper` it beats myopic and coop
  (docs/results/issue14/improve_myopic/RESULTS.md); it is the base of the ``gated`` policy.
* ``CoopGreedy`` (ours, "coop"): cooperative and T_UB-aware. Among known fires nobody is servicing
  and within ``radius_m`` of the scout, take the one with the largest value rate
  ``I / (travel + observe + T_UB)`` (same duration model as the environment); otherwise explore.
  The radius keeps scouts near their own sweep: with gamma = 0.999 per 10 s a far detour costs
  little discount but delays the sweep, which is what finding fires depends on (a version without
  the radius scored about 5 points lower in a 20-episode check).
"""

from __future__ import annotations

import numpy as np

from .durations import TeamModel, exploit_duration_estimate, exploit_duration_estimates
from .encoding import ObservationInput, fire_arrays

__all__ = ["EpsilonGreedy", "Myopic", "MaskedMyopic", "CoopGreedy"]


class EpsilonGreedy:
    def __init__(self, eps: float):
        if not 0.0 <= eps <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {eps}")
        self.eps = float(eps)
        self.name = f"egreedy:{self.eps:g}"

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        n = len(inp.fires)
        if n and rng.random() < self.eps:
            return int(rng.integers(1, n + 1))
        return 0


class Myopic:
    name = "myopic"

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        return self.choose(inp)

    @staticmethod
    def choose(inp: ObservationInput, ok: np.ndarray | None = None) -> int:
        """The rule: the oldest (lowest track id) fire this scout found, among the options ``ok`` allows
        (default all; option 0, explore, is always allowed); explore if there is none."""
        mine = [(f.track_id, i) for i, f in enumerate(inp.fires, start=1)
                if f.found_by == inp.agent_index and (ok is None or ok[i])]
        return min(mine)[1] if mine else 0


class MaskedMyopic:
    name = "myopic-masked"

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        free = np.fromiter((not f.being_serviced for f in inp.fires), dtype=bool, count=len(inp.fires))
        return Myopic.choose(inp, np.concatenate([[True], free]))


class CoopGreedy:
    name = "coop"

    def __init__(self, team: TeamModel, radius_m: float = 300.0):
        self.team, self.radius_m = team, radius_m

    def act(self, inp: ObservationInput, rng: np.random.Generator) -> int:
        pe, pn = inp.scouts_e_n[inp.agent_index]
        if inp.fires and inp.tankers and all(tk.heading_rad is not None for tk in inp.tankers):
            return self._act_vectorised(inp, pe, pn)
        best, best_v = 0, 0.0
        for i, f in enumerate(inp.fires, start=1):
            if f.being_serviced:
                continue
            travel, service = exploit_duration_estimate(pe, pn, f, inp.tankers, inp.t_s, self.team)
            if travel * self.team.scout_speed_m_s > self.radius_m:
                continue
            v = f.intensity_kw_m / (travel + self.team.observe_time_s + service)
            if v > best_v:
                best, best_v = i, v
        return best

    def _act_vectorised(self, inp: ObservationInput, pe: float, pn: float) -> int:
        """The same rule over arrays (tankers with a pose: the planner's bound per candidate)."""
        fa = fire_arrays(inp)
        travel, service = exploit_duration_estimates(pe, pn, fa["e_m"], fa["n_m"], fa["speed_m_s"],
                                                     fa["speed_std_m_s"], inp.tankers, inp.t_s, self.team)
        v = fa["intensity_kw_m"] / (travel + self.team.observe_time_s + service)
        ok = (fa["serviced"] == 0) & (travel * self.team.scout_speed_m_s <= self.radius_m) & (v > 0.0)
        if not ok.any():
            return 0
        return int(np.argmax(np.where(ok, v, -np.inf))) + 1
