"""A FirefightCore copied mid-episode continues exactly as the original, and shares no state with it.

The paired-rollout experiments of issue 14 (docs/results/issue14/headroom/) branch the environment
with ``copy.deepcopy`` at a decision and fly each option in its own copy; this is what they rely on.
"""

import copy

import numpy as np
import pytest

from contracts.scenario import load_scenario
from policy.baselines import EpsilonGreedy, MaskedMyopic
from policy.discrete_event import FirefightCore

SEED = 30_000_123
BRANCH_AT = 60


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper")


def _to_end(core: FirefightCore, pol, rng) -> list[int]:
    actions = []
    while not core.done:
        a = pol.act(core.observation_input(), rng)
        actions.append(a)
        core.step(a)
    return actions


def _record(core: FirefightCore) -> tuple:
    return core.metrics(), list(core.reward_log), list(core.reward_scout), copy.deepcopy(core.plan_log)


def _advance(core: FirefightCore, pol, rng, n: int) -> list[int]:
    actions = []
    for _ in range(n):
        a = pol.act(core.observation_input(), rng)
        actions.append(a)
        core.step(a)
    return actions


def test_copy_continues_like_the_original(paper):
    pol = MaskedMyopic()
    core = FirefightCore(paper)
    core.reset(SEED)
    _advance(core, pol, np.random.default_rng(0), BRANCH_AT)
    twin = copy.deepcopy(core)
    a_orig = _to_end(core, pol, np.random.default_rng(1))
    a_twin = _to_end(twin, pol, np.random.default_rng(1))
    assert a_orig == a_twin
    assert _record(core) == _record(twin)
    assert core.metrics().n_decisions > BRANCH_AT + 100  # the branch was mid-episode


def test_copy_shares_no_state_with_the_original(paper):
    """Flying the copy differently (and drawing from its RNG) leaves the original's future unchanged:
    the original then ends exactly as an uncopied replay of the same actions."""
    pol = MaskedMyopic()
    core = FirefightCore(paper)
    core.reset(SEED)
    head = _advance(core, pol, np.random.default_rng(0), BRANCH_AT)
    twin = copy.deepcopy(core)
    _to_end(twin, EpsilonGreedy(1.0), np.random.default_rng(5))  # a different future in the copy
    _to_end(core, pol, np.random.default_rng(1))

    replay = FirefightCore(paper)
    replay.reset(SEED)
    for a in head:
        replay.step(a)
    _to_end(replay, pol, np.random.default_rng(1))
    assert _record(core) == _record(replay)
