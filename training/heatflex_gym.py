"""heatflex's BuildingEnv as a Gymnasium environment.

Everything the agent sees and is rewarded for is computed in Rust (`heatflex_env_core`, the same
code the service runs); this class only adapts the interface. Observations are the 28 values of
the policy spec, normalised as the policy network sees them; the exported ONNX graph applies the
same normalisation to raw observations."""

from __future__ import annotations

import json

import gymnasium as gym
import heatflex_env_core as core
import numpy as np
from gymnasium import spaces


class HeatflexEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(
        self,
        mode: str = "comfort",
        flex_rewards: bool = False,
        start: str = "2024-09-01",
        end: str = "2024-12-31",
        schedule: str = "none",
        forecast: list[float] | None = None,
        plant: str = "native",
        weights_json: str | None = None,
    ):
        super().__init__()
        self.core = core.BuildingEnv(
            mode=mode,
            flex_rewards=flex_rewards,
            start=start,
            end=end,
            schedule=schedule,
            forecast=forecast,
            plant=plant,
            normalised=True,
            weights_json=weights_json,
        )
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(28,), dtype=np.float32)
        self.action_space = spaces.MultiDiscrete([7, 11])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # The episode's random congestion schedule comes from the Gymnasium generator, so a
        # seeded reset reproduces the episode.
        episode_seed = int(self.np_random.integers(0, 2**63 - 1))
        obs = self.core.reset(episode_seed)
        return np.asarray(obs, dtype=np.float32), {}

    def step(self, action):
        obs, reward, done, info = self.core.step(int(action[0]), int(action[1]))
        # The period ends: a time limit, i.e. truncation.
        return np.asarray(obs, dtype=np.float32), float(reward), False, bool(done), info

    def summary(self) -> dict:
        """KPIs, flexibility outcomes and hourly energy of the episode so far."""
        return json.loads(self.core.summary_json())


def spec() -> dict:
    return json.loads(core.spec_json())


def spec_hash() -> str:
    return core.spec_hash()
