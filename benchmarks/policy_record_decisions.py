"""Record every decision of greedy episodes and of random inputs, to compare two source trees bit for bit.

    cd <tree> && PYTHONPATH=. python <this tree>/benchmarks/policy_record_decisions.py OUT.pkl [RANDOM_INPUTS_FROM]

Run it in both trees (e.g. the base commit in ``git worktree add DIR <commit>`` and this one) and compare the
two pickles (``==``). Per case: every decision's action, ``last_q_values`` (dtype and bytes) and the sartsa
policy's ``last_allowed()`` bytes, and each episode's metrics. Cases: the shipped ``sartsa_paper.pt`` on
``paper``; ``sartsa_paper_v1.pt`` (no planner features) on ``paper_v1`` with ``LEGACY_ENV`` and on ``paper``
(tankers with a pose, which that net must not see); ``sartsa_demo.pt`` on ``demo``; ``gated`` on ``paper``.
With ``RANDOM_INPUTS_FROM`` (a path to this tree's tests/policy/test_policy_fast_path_regression.py, whose
``_random_input`` makes them): also 1500 random inputs per checkpoint (heading-search fallback, masks,
explore-return beyond the cap). Prints a hash per case.
"""

from __future__ import annotations

import hashlib
import importlib.util
import pickle
import sys

import numpy as np


def main(out_path: str, random_from: str | None = None) -> None:
    from contracts.scenario import load_scenario
    from policy.api import CHECKPOINT_DIR, load_policy
    from policy.discrete_event import LEGACY_ENV, FirefightCore
    from policy.encoding import MapSpec

    cases = [  # (label, spec, scenario, env, seeds)
        ("paper", str(CHECKPOINT_DIR / "sartsa_paper.pt"), "paper", None, (30_000_000, 30_000_001, 7)),
        ("paper_v1-legacy", str(CHECKPOINT_DIR / "sartsa_paper_v1.pt"), "paper_v1", LEGACY_ENV,
         (20_001_000, 20_001_001, 5)),
        ("paper_v1-on-planner-env", str(CHECKPOINT_DIR / "sartsa_paper_v1.pt"), "paper", None, (30_000_000, 11)),
        ("demo", str(CHECKPOINT_DIR / "sartsa_demo.pt"), "demo", None, (20_001_000, 20_001_001, 20_001_002, 3)),
        ("gated", "gated", "paper", None, (30_000_000, 30_000_002)),
    ]
    make_input = None
    if random_from:
        spec = importlib.util.spec_from_file_location("_inputs", random_from)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        make_input = mod._random_input
    out = {}
    for label, spec, scen, env, seeds in cases:
        sc = load_scenario(scen)
        pol = load_policy(spec, sc)
        inner = pol.net if label == "gated" else pol
        core = FirefightCore(sc, env)
        rng = np.random.default_rng(0)
        rec = []
        for seed in seeds:
            core.reset(seed)
            while not core.done:
                a = pol.act(core.observation_input(), rng)
                q = pol.last_q_values
                rec.append((a, q.dtype.str, q.tobytes(), inner.last_allowed().tobytes()))
                core.step(a)
            rec.append(repr(core.metrics()))
        out[label] = rec
        n = sum(isinstance(r, tuple) for r in rec)
        if make_input is not None and label != "paper_v1-legacy":
            m, rng, rnd = MapSpec.from_scenario(sc), np.random.default_rng(77), []
            for _ in range(1500):
                a = pol.act(make_input(rng, m), rng)
                rnd.append((a, pol.last_q_values.tobytes(), inner.last_allowed().tobytes()))
            out[label + "-random"] = rnd
        print(label, "decisions", n, "hash", hashlib.sha256(pickle.dumps(rec)).hexdigest()[:16], flush=True)
    with open(out_path, "wb") as fh:
        pickle.dump(out, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else None)
