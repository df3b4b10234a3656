"""The Gymnasium face of BuildingEnv: Gymnasium's own checker, seeding, and the spec."""

import sys
from pathlib import Path

import numpy as np
from gymnasium.utils.env_checker import check_env

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import heatflex_env_core as core  # noqa: E402
from heatflex_gym import HeatflexEnv, spec, spec_hash  # noqa: E402


def test_check_env_passes():
    check_env(HeatflexEnv(start="2024-09-01", end="2024-09-03"), skip_render_check=True)


def test_flex_env_passes_check_env():
    env = HeatflexEnv(
        mode="economy",
        flex_rewards=True,
        start="2024-09-01",
        end="2024-09-03",
        schedule="random",
        forecast=[1.0] * 48,
    )
    check_env(env, skip_render_check=True)


def rollout(env, seed, steps=300):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(0)
    out, rewards = [obs], []
    for _ in range(steps):
        obs, r, _, _, _ = env.step(rng.integers([0, 0], [7, 11]))
        out.append(obs)
        rewards.append(r)
    return np.array(out), np.array(rewards)


def test_seeded_episodes_repeat_and_seeds_differ():
    kwargs = dict(
        mode="comfort",
        flex_rewards=True,
        start="2024-09-01",
        end="2024-09-08",
        schedule="random",
        forecast=[0.8] * (7 * 24),
    )
    a_obs, a_r = rollout(HeatflexEnv(**kwargs), seed=5, steps=2000)
    b_obs, b_r = rollout(HeatflexEnv(**kwargs), seed=5, steps=2000)
    c_obs, _ = rollout(HeatflexEnv(**kwargs), seed=6, steps=2000)
    assert np.array_equal(a_obs, b_obs) and np.array_equal(a_r, b_r)
    # Another seed draws another congestion schedule: the request signal differs somewhere.
    req = [o["name"] for o in spec()["observations"]].index("flex_req_signal")
    assert not np.array_equal(a_obs[:, req], c_obs[:, req])


def test_spec_matches_the_observations():
    s = spec()
    assert [o["name"] for o in s["observations"]] == core.observation_names()
    assert len(s["observations"]) == 28 and s["action_nvec"] == [7, 11]
    assert len(spec_hash()) == 64
    raw = core.BuildingEnv(start="2024-09-01", end="2024-09-02", normalised=False).reset(1)
    norm = core.BuildingEnv(start="2024-09-01", end="2024-09-02", normalised=True).reset(1)
    expected = [(x - o["offset"]) / o["scale"] for x, o in zip(raw, s["observations"], strict=True)]
    assert np.allclose(norm, expected, atol=1e-5)


def test_bad_arguments_are_refused():
    import pytest

    with pytest.raises(ValueError, match="mode"):
        core.BuildingEnv(mode="luxury")
    with pytest.raises(ValueError, match="start"):
        core.BuildingEnv(start="September")
    env = core.BuildingEnv(start="2024-09-01", end="2024-09-02")
    env.reset(0)
    with pytest.raises(ValueError, match="offset"):
        env.step(7, 0)
