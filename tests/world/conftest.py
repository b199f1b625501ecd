"""Shared, module-reused jitted world functions (compiled once per session)."""

import functools

import jax
import pytest

import cidjax.world as world
from cidjax.world import env
from cidjax.world.config import default_world_config

BATCH = 64
STEPS = 200  # 50 s


@pytest.fixture(scope="session")
def config():
    return default_world_config()


@pytest.fixture(scope="session")
def run_batch(config):
    """(keys [BATCH], scenarios [BATCH]) -> EpisodeRecord with lane keeping, STEPS steps.

    Calls the library's jitted function the way the CLI does, so compilations are shared.
    """
    return lambda keys, scenarios: world.rollout_batch(keys, scenarios, config, num_steps=STEPS)


@pytest.fixture(scope="session")
def run_single(config):
    return lambda key, scenario: world.rollout(key, scenario, config, num_steps=STEPS)


@pytest.fixture(scope="session")
def step_fn(config):
    return jax.jit(functools.partial(env.step, config=config))
