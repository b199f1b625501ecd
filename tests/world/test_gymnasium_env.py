"""cidjax's world as gymnasium environments (`cidjax/<Suite>-v0`)."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from cidjax.errors import UserError  # noqa: E402
from cidjax.world import gymnasium_env  # noqa: E402
from cidjax.world.features import EGO_FEATURES, EXO_FEATURES  # noqa: E402


@pytest.fixture(scope="module")
def env():
    """One env for the module, so that the world's reset and step compile once."""
    made = gymnasium.make("cidjax/Adversarial-v0")
    yield made
    made.close()


def test_every_suite_is_registered():
    assert set(gymnasium_env.ENV_IDS) <= set(gymnasium.registry)
    assert "cidjax/Normal-v0" in gymnasium_env.ENV_IDS
    assert "cidjax/Scenario2-v0" in gymnasium_env.ENV_IDS
    assert gymnasium.spec("cidjax/Scenario2-v0").kwargs == {"suite": "scenario-2"}


def test_spaces_are_the_documented_ones(env):
    assert env.observation_space.shape == (len(EGO_FEATURES) + 6 * len(EXO_FEATURES),)
    assert env.observation_space.dtype == np.float32
    assert env.action_space == gymnasium.spaces.Discrete(3)


def test_check_env_passes(env):
    check_env(env.unwrapped, skip_render_check=True)


def test_same_seed_same_episode_and_a_step(env):
    first, info = env.reset(seed=7)
    again, info_again = env.reset(seed=7)
    np.testing.assert_array_equal(first, again)
    assert info == info_again and info["scenario"].startswith("adversarial/")
    assert env.observation_space.contains(first)
    rewards = []
    for action in (0, 1, 0, 2):
        obs, reward, terminated, truncated, step_info = env.step(action)
        rewards.append(reward)
        assert env.observation_space.contains(obs)
        assert not truncated and step_info["outcome"] in ("running", "collision", "success")
        if terminated:
            break
    env.reset(seed=7)
    again_rewards = [env.step(a)[1] for a in (0, 1, 0, 2)[: len(rewards)]]
    assert again_rewards == rewards
    fixed, fixed_info = env.reset(options={"scenario_seed": 3})
    assert fixed_info["scenario_seed"] == 3


def test_bad_input_is_a_clear_error(env):
    env.reset(seed=0)
    with pytest.raises(UserError, match=r"action must be 0 \(lane keep\), 1 \(left\) or 2"):
        env.unwrapped.step(5)
    with pytest.raises(UserError, match="unknown suite 'nope'; allowed: adversarial"):
        gymnasium_env.CidjaxEnv("nope")
    with pytest.raises(UserError, match="max_exo must be in 1..11"):
        gymnasium_env.CidjaxEnv("normal", max_exo=0)
