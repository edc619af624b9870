"""Gated improvement over myopic (issue 14, a pre-registered experiment; not a product policy).

    PYTHONPATH=. python docs/results/issue14/improve_myopic/gated.py --trials 30 --seed 2 \
        --policies gated:PT:1,gated:PO:2,myopic-masked,myopic --report DIR --json FILE

A policy ``gated:<ARM>:<DELTA>`` flies myopic among the options the net allows (no fire with a drop
in flight: the behaviour PT and PO were trained on, ``myopic-masked``) and leaves it only where the
net's greedy option is better than myopic's choice by more than DELTA points of reward in the net's
own Q (Q is in units of 100 points). DELTA 0 is the net's greedy policy; DELTA infinite is
``myopic-masked``. ARM: PT = logs/issue14/pi_team/checkpoint.pt, PO = logs/issue14/pi_own/checkpoint.pt
(or any checkpoint path). Every other spec is a ``policy.evaluate`` one. The worlds, the per-trial RNGs,
the statistics and the report are ``policy.evaluate``'s (the custom policies are handed to its
per-process policy cache, so the trials run serially in this process).
"""

import argparse
import json
import shlex
import sys
from pathlib import Path

import numpy as np

from contracts.scenario import load_scenario
from policy import evaluate as ev
from policy.api import load_policy
from policy.baselines import Myopic
from policy.discrete_event import FirefightCore
from policy.encoding import allowed_options

ARMS = {"PT": "logs/issue14/pi_team/checkpoint.pt", "PO": "logs/issue14/pi_own/checkpoint.pt"}


class GatedMyopic:
    def __init__(self, net_policy, delta_points: float, name: str):
        self.net, self.delta_q, self.name = net_policy, delta_points / 100.0, name
        self.n_changes = self.n_decisions = 0

    def act(self, inp, rng: np.random.Generator) -> int:
        q = self.net.q_values(inp)
        ok = allowed_options(self.net._last_features.f, self.net.mask_serviced)
        m = Myopic.choose(inp, ok)
        a = int(np.argmax(np.where(ok, q, -np.inf)))
        self.n_decisions += 1
        if q[a] - q[m] > self.delta_q:
            self.n_changes += 1
            return a
        return m


class MaskedMyopic:
    """Myopic among the options a masked net allows (no fire with a drop in flight)."""

    name = "myopic-masked"

    def act(self, inp, rng: np.random.Generator) -> int:
        free = np.array([True] + [not f.being_serviced for f in inp.fires])
        return Myopic.choose(inp, free)


def custom_policy(spec: str, sc):
    if spec == "myopic-masked":
        return MaskedMyopic()
    if spec.startswith("gated:"):
        _, arm, delta = spec.split(":")
        return GatedMyopic(load_policy(ARMS.get(arm, arm), sc), float(delta), spec)
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--trials", type=int, required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--policies", required=True)
    ap.add_argument("--report", type=Path, required=True)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--reference", default=None, help="the report's reference policy (default: the first)")
    args = ap.parse_args(argv)
    sc = load_scenario(args.scenario)
    specs = [s.strip() for s in args.policies.split(",") if s.strip()]
    custom = {}
    for s in specs:
        pol = custom_policy(s, sc)
        if pol is not None:
            custom[s] = pol
            ev._POLICY_CACHE[ev._policy_key(sc, s, None)] = (pol, FirefightCore(sc, None))
    res = ev.evaluate(sc, specs, args.trials, args.seed, quiet=True)
    for s, pol in custom.items():
        if isinstance(pol, GatedMyopic):
            res["policies"][s]["changed_decisions"] = pol.n_changes / max(pol.n_decisions, 1)
    ref = args.reference or specs[0]
    ev.add_stats(res, ref)
    cmd = "PYTHONPATH=. python docs/results/issue14/improve_myopic/gated.py " + shlex.join(argv or sys.argv[1:])
    ev.write_report(res, args.report, ref, cmd)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(res, indent=1, default=ev._json_default))
    print(f"report: {args.report / 'EVALUATION.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
