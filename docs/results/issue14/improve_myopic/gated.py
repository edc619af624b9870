"""Gated improvement over myopic: the runs of issue 14's pre-registered experiment (the rule is now the
product's ``gated`` policy, ``policy.gated``; this script evaluates nets by their arm names).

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

from contracts.scenario import load_scenario
from policy import evaluate as ev
from policy.api import load_policy
from policy.discrete_event import FirefightCore
from policy.gated import GatedPolicy

ARMS = {"PT": "logs/issue14/pi_team/checkpoint.pt", "PO": "logs/issue14/pi_own/checkpoint.pt",
        "PO6000": "logs/issue14/pi_own_6000/checkpoint.pt"}


def custom_policy(spec: str, sc):
    """``gated:<ARM>:<DELTA>`` with an arm's name for its checkpoint (the product's ``policy.gated``
    rule; when this experiment ran it was a copy here, and tests/policy/test_policy_gated.py checks that
    the product reproduces the recorded test). ``myopic-masked`` and the rest: ``policy.evaluate``'s own."""
    if spec.startswith("gated:"):
        _, arm, delta = spec.split(":")
        return GatedPolicy(load_policy(ARMS.get(arm, arm), sc), float(delta), spec)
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
        res["policies"][s]["changed_decisions"] = pol.changed / max(pol.decisions, 1)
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
