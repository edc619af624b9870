"""The ``myopic-masked`` and ``gated`` policies (issue 14, docs/results/issue14/improve_myopic/): each
against an independent computation (the fires' own flags, the net's own greedy policy, the
pre-registered test's recorded numbers)."""

import json
from pathlib import Path

import numpy as np
import pytest

from contracts.scenario import load_scenario
from policy.api import CHECKPOINT_DIR, PolicyError, SartsaPolicy, load_policy
from policy.baselines import MaskedMyopic, Myopic
from policy.discrete_event import FirefightCore
from policy.evaluate import run_trials
from policy.gated import GatedPolicy
from policy.rollout import run_policy_episode

TEST100 = Path(__file__).parents[2] / "docs/results/issue14/improve_myopic/gated_test100/evaluation.json"


@pytest.fixture(scope="module")
def paper():
    sc = load_scenario("paper")
    return sc, FirefightCore(sc)


def _decisions(core, policy, seeds, limit=600):
    """(input, choice) of ``policy``'s decisions on the worlds ``seeds`` (the first ``limit`` of each)."""
    rng = np.random.default_rng(0)
    out = []
    for seed in seeds:
        core.reset(seed)
        while not core.done and len(out) < limit * (1 + seeds.index(seed)):
            inp = core.observation_input()
            a = policy.act(inp, rng)
            out.append((inp, a))
            core.step(a)
    return out


def test_masked_myopic_is_myopic_that_never_takes_a_fire_with_a_drop_in_flight(paper):
    sc, core = paper
    n_differs = 0
    for inp, a in _decisions(core, MaskedMyopic(), [3, 4]):
        own = sorted((f.track_id, i) for i, f in enumerate(inp.fires, start=1) if f.found_by == inp.agent_index)
        free = [(t, i) for t, i in own if not inp.fires[i - 1].being_serviced]
        assert a == (free[0][1] if free else 0)
        n_differs += a != Myopic().act(inp, None)
    assert n_differs > 10  # the mask mattered in this sample


def test_gate_zero_is_the_nets_greedy_policy_and_a_huge_gate_is_masked_myopic(paper):
    sc, core = paper
    net = load_policy("gated", sc).net
    seed = 20_001_003
    greedy, _ = run_policy_episode(core, seed, SartsaPolicy(net.net, net.team, net.meta), np.random.default_rng(0))
    gate0, _ = run_policy_episode(core, seed, GatedPolicy(net, 0.0), np.random.default_rng(0))
    masked, _ = run_policy_episode(core, seed, MaskedMyopic(), np.random.default_rng(0))
    huge = GatedPolicy(net, 1e9)
    gate_huge, _ = run_policy_episode(core, seed, huge, np.random.default_rng(0))
    assert gate0 == greedy and gate_huge == masked and huge.changed == 0 < huge.decisions
    assert greedy != masked


def test_every_change_of_the_gate_clears_it_and_is_the_nets_best_allowed_option(paper):
    sc, core = paper
    pol = load_policy("gated:" + str(CHECKPOINT_DIR / "gated_paper.pt") + ":1", sc)
    n_changed = 0
    rng = np.random.default_rng(0)
    core.reset(20_001_004)
    while not core.done:
        inp = core.observation_input()
        a = pol.act(inp, rng)
        q = pol.last_q_values
        free = [True] + [not f.being_serviced for f in inp.fires]  # from the fires, not the features
        m = Myopic.choose(inp, np.array(free))
        if a != m:
            n_changed += 1
            assert free[a] and q[a] - q[m] > 0.01
            assert q[a] == max(q[i] for i in range(len(q)) if free[i])
        core.step(a)
    assert n_changed == pol.changed > 0


def test_the_shipped_gated_policy_reproduces_its_preregistered_test(paper):
    """Two of the 100 test worlds on which the gate changed the outcome (it differs from masked myopic there)."""
    sc, _ = paper
    rec = json.loads(TEST100.read_text())
    got = run_trials((sc, "gated", 1, [(k, rec["world_seeds"][k]) for k in (3, 4)], None))
    for j, k in enumerate((3, 4)):
        assert got[j][0].discounted_reward == rec["policies"]["gated:PO:4"]["per_trial"]["discounted_reward"][k]
        assert got[j][0].t_extinguish_all_s == rec["policies"]["gated:PO:4"]["per_trial"]["t_extinguish_all_s"][k]
        assert (rec["policies"]["gated:PO:4"]["per_trial"]["discounted_reward"][k]
                != rec["policies"]["myopic-masked"]["per_trial"]["discounted_reward"][k])
    assert load_policy("gated", sc).delta_points == 4.0


@pytest.mark.parametrize("spec, scenario, message", [
    ("gated", "demo", "no gated policy is shipped for scenario 'demo'"),
    ("gated:/nonexistent/x.pt:1", "paper", "not found"),
    ("gated:" + str(CHECKPOINT_DIR / "gated_paper.pt") + ":four", "paper", "is not a number"),
    ("gated:" + str(CHECKPOINT_DIR / "gated_paper.pt") + ":-1", "paper", ">= 0"),
    ("gated:" + str(CHECKPOINT_DIR / "sartsa_paper.pt"), "paper", "records no gate"),
    ("gated::", "paper", "bad policy spec"),
])
def test_bad_gated_specs_get_a_clear_error(spec, scenario, message):
    with pytest.raises(PolicyError, match=message):
        load_policy(spec, load_scenario(scenario))
