"""Run episodes of the core environment: with any Policy (evaluation) or with the learner (training).

For training, each scout's timeline is turned into Eq. 8 transitions with its reward buffer
``B_i`` (see `policy.sartsa`): a team reward logged at ``t_k`` is added to each scout's open
transition that started at ``t_i < t_k``, discounted by ``gamma^(t_k - t_i)`` and weighted by that
scout's share of it (``TrainConfig.credit``: 1 for everyone with "team", 1 for the drop's scout with "own").
"""

from __future__ import annotations

import time

import numpy as np

from .discrete_event import EpisodeMetrics, FirefightCore
from .encoding import allowed_options
from .sartsa import REWARD_SCALE, Features, behaviour_choice, choose_action

__all__ = ["run_policy_episode", "run_learning_episode"]


def run_policy_episode(core: FirefightCore, seed: int, policy,
                       rng: np.random.Generator, clock=time.perf_counter) -> tuple[EpisodeMetrics, float]:
    """One episode with ``policy``; returns the metrics and the seconds spent inside ``policy.act``
    (by ``clock``: wall time, or e.g. ``time.thread_time`` for CPU time)."""
    core.reset(seed)
    t_pol = 0.0
    while not core.done:
        inp = core.observation_input()
        t0 = clock()
        a = policy.act(inp, rng)
        t_pol += clock() - t0
        core.step(a)
    return core.metrics(), t_pol


def run_learning_episode(core: FirefightCore, seed: int, learner, eps: float, rng: np.random.Generator,
                         store=None) -> EpisodeMetrics:
    """One epsilon-greedy episode; every completed per-scout transition goes to ``store(item)``."""
    core.reset(seed)
    gamma = learner.gamma  # the learning discount (the scenario's unless TrainConfig.train_gamma_per_s)
    pending: list = [None] * core.n_scouts  # [features, action, t_i, B]
    n_log = 0
    team = learner.cfg.credit == "team"

    def share(k: int, j: int) -> float:
        """Scout j's share of reward k: all of it (team), or all if j's exploit ordered the drop (own)."""
        return 1.0 if team else float(core.reward_scout[k] == j)

    def credit():
        nonlocal n_log
        for k in range(n_log, len(core.reward_log)):
            t_k, r = core.reward_log[k]
            for j, p in enumerate(pending):
                if p is not None and t_k > p[2]:
                    w = share(k, j)
                    if w:
                        p[3] += w * gamma ** (t_k - p[2]) * r * REWARD_SCALE
        n_log = len(core.reward_log)

    while not core.done:
        i = core.current
        credit()
        inp = core.observation_input()
        feats: Features = learner.featurize(inp, core.team)
        learner.eps = eps  # the "expected" target's policy
        a = choose_action(learner, feats, eps, rng, inp)
        if pending[i] is not None and store is not None:
            f_i, a_i, t_i, b_i = pending[i]
            store((f_i, a_i, b_i, core.t - t_i, feats, a, False))
        pending[i] = [feats, a, core.t, 0.0]
        core.step(a)
    credit()
    if store is not None:
        for j, p in enumerate(pending):
            if p is None:
                continue
            if core.terminated:  # every fire out: nothing left to earn, no bootstrap
                store((p[0], p[1], p[3], core.t - p[2], p[0], p[1], True))
            else:  # cut at the time limit: the episode did not end, bootstrap from the state at the cut
                inp_end = core.observation_input(agent=j)
                f_end = learner.featurize(inp_end, core.team)
                # the behaviour's non-random choice there (Q's greedy option, or the heuristic's)
                a_end = behaviour_choice(learner, f_end, allowed_options(f_end.f, learner.cfg.mask_serviced), inp_end)
                store((p[0], p[1], p[3], core.t - p[2], f_end, a_end, False))
    return core.metrics()
