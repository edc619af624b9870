"""PettingZoo AEC adapter over :class:`policy.discrete_event.FirefightCore` (the MA-POSMDP).

``agent_selection`` is the scout whose "became idle" event fired; agents act asynchronously, so
the same scout may be selected several times in a row. Observation of the selected agent:
``{"observation": (k, h, w) float32 feature maps, "action_mask": (1 + max_tracks,) int8}``
with mask[0] = explore and mask[i] = exploit known fire i-1 (re-exploiting allowed). Rewards are
the team's undiscounted impulses since the agent last acted (PettingZoo's cumulative-reward
convention); their times, which Eq. 9 needs, are in ``infos[agent]["reward_times_s"]``.
``infos[agent]["t_s"]`` is the simulation time of the current decision.
"""

from __future__ import annotations

import functools

import gymnasium
import numpy as np
from pettingzoo import AECEnv

from .discrete_event import EnvConfig, FirefightCore
from .encoding import K_MAPS, encode_observation

__all__ = ["FirefightAEC", "make_env"]


class FirefightAEC(AECEnv):
    metadata = {"name": "firefight_maposmdp_v0", "render_modes": [], "is_parallelizable": False}

    def __init__(self, scenario, config: EnvConfig | None = None):
        super().__init__()
        self.core = FirefightCore(scenario, config)
        self.possible_agents = [f"scout_{i}" for i in range(self.core.n_scouts)]
        self._max_actions = 1 + scenario.fire.max_spots
        m = scenario.map
        self._obs_shape = (K_MAPS, m.height_cells, m.width_cells)
        self._seed = scenario.seed
        self._n_rew = 0

    @functools.cache  # noqa: B019 - PettingZoo's recommended pattern
    def observation_space(self, agent):
        return gymnasium.spaces.Dict({
            "observation": gymnasium.spaces.Box(-np.inf, np.inf, self._obs_shape, dtype=np.float32),
            "action_mask": gymnasium.spaces.Box(0, 1, (self._max_actions,), dtype=np.int8),
        })

    @functools.cache  # noqa: B019
    def action_space(self, agent):
        return gymnasium.spaces.Discrete(self._max_actions)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seed = int(seed)
        self.core.reset(self._seed)
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {"t_s": 0.0, "reward_times_s": []} for a in self.agents}
        self._n_rew = 0
        self._sync()

    def _sync(self) -> None:
        """Publish the core's state: the selected agent, new rewards, end of episode."""
        core = self.core
        new = core.reward_log[self._n_rew:]
        self._n_rew = len(core.reward_log)
        total = float(sum(r for _, r in new))
        for a in self.agents:
            self.rewards[a] = total
            self.infos[a] = {"t_s": core.t, "reward_times_s": [t for t, _ in new]}
        if core.done:
            for a in self.agents:
                self.terminations[a] = core.terminated
                self.truncations[a] = core.truncated
            self.agent_selection = self.agents[0] if self.agents else None
        else:
            self.agent_selection = self.possible_agents[core.current]
        self._accumulate_rewards()

    def observe(self, agent):
        i = self.possible_agents.index(agent)
        inp = self.core.observation_input(i)
        obs = encode_observation(inp).dense()
        mask = np.zeros(self._max_actions, dtype=np.int8)
        if not self.core.done:
            mask[: 1 + min(len(inp.fires), self._max_actions - 1)] = 1
        return {"observation": obs, "action_mask": mask}

    def step(self, action):
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        self._cumulative_rewards[agent] = 0.0
        self.core.step(int(action))
        self._sync()

    def render(self):
        return None

    def close(self):
        pass


def make_env(scenario, config: EnvConfig | None = None) -> FirefightAEC:
    return FirefightAEC(scenario, config)
