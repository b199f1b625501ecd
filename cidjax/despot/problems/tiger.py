"""Tiger (Kaelbling, Littman and Cassandra, "Planning and acting in partially observable
stochastic domains", AI 1998), as in the DESPOT examples (examples/cpp_models/tiger).

A tiger is behind the left (0) or right (1) door. Actions: OPEN_LEFT (0), OPEN_RIGHT (1),
LISTEN (2). Listening costs -1 and reports the tiger's side correctly with probability 0.85.
Opening the tiger's door gives -100, the other door +10. gamma = 0.95.

`episodic=True` (default here): opening a door ends the episode, so a run has a well-defined
total discounted return whose optimum the tests compute independently. `episodic=False`:
the classic continuing problem, where opening a door resets the tiger uniformly at random.

Observation keys: 0 = heard left, 1 = heard right, 2 = nothing (after opening a door).
State: int32[] the tiger's door; the model has no parameters (`params`: None). Bounds:
upper = +10 (open the right door now; 10/(1-gamma) when continuing); default policy: open
the door opposite to the one last heard, listen when nothing was heard yet (a real policy
over observations, so its value is a lower bound).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cidjax.despot.base import Model, StepOutput
from cidjax.despot.belief import ParticleBelief
from cidjax.despot.problems.problem import Problem

OPEN_LEFT, OPEN_RIGHT, LISTEN = 0, 1, 2
HEAR_LEFT, HEAR_RIGHT, NOTHING = 0, 1, 2
NOISE = 0.15
DISCOUNT = 0.95


def _step(
    params: None, state: jax.Array, action: jax.Array, random: jax.Array, episodic: bool
) -> StepOutput:
    del params
    u = random[0]
    listen = action == LISTEN
    heard = jnp.where(u < 1.0 - NOISE, state, 1 - state)
    opened_right_door = action != state
    reward = jnp.where(listen, -1.0, jnp.where(opened_right_door, 10.0, -100.0))
    if episodic:
        next_state = state
        terminal = ~listen
    else:
        next_state = jnp.where(listen, state, (u < 0.5).astype(jnp.int32))
        terminal = jnp.bool_(False)
    obs = jnp.where(listen, heard, NOTHING).astype(jnp.int32)
    return StepOutput(next_state.astype(jnp.int32), reward.astype(jnp.float32), obs, terminal)


def _obs_likelihood(
    params: None, next_state: jax.Array, action: jax.Array, obs: jax.Array
) -> jax.Array:
    del params
    listen = action == LISTEN
    p_listen = jnp.where(obs == next_state, 1.0 - NOISE, NOISE)
    p_open = jnp.where(obs == NOTHING, 1.0, 0.0)
    return jnp.where(listen, jnp.where(obs == NOTHING, 0.0, p_listen), p_open).astype(jnp.float32)


def _default_policy(
    params: None, state: jax.Array, last_obs: jax.Array, key: jax.Array
) -> jax.Array:
    del params, state, key
    return jnp.where(
        last_obs == HEAR_LEFT, OPEN_RIGHT, jnp.where(last_obs == HEAR_RIGHT, OPEN_LEFT, LISTEN)
    ).astype(jnp.int32)


@functools.lru_cache(maxsize=4)
def tiger_model(episodic: bool = True) -> Model:
    """The Tiger model (cached, so that jit sees the same static object)."""
    upper = 10.0 if episodic else 10.0 / (1.0 - DISCOUNT)
    return Model(
        num_actions=3,
        discount=DISCOUNT,
        step=functools.partial(_step, episodic=episodic),
        upper_bound=lambda params, s: jnp.float32(upper),
        default_policy=_default_policy,
        obs_likelihood=_obs_likelihood,
        num_random=1,
        name="tiger" if episodic else "tiger-continuing",
    )


def _initial_belief(true_state: jax.Array) -> ParticleBelief:
    del true_state
    return ParticleBelief(
        states=jnp.array([0, 1], jnp.int32), weights=jnp.array([0.5, 0.5], jnp.float32)
    )


def _sample_state(key: jax.Array) -> jax.Array:
    return jax.random.bernoulli(key).astype(jnp.int32)


@functools.lru_cache(maxsize=4)
def tiger(episodic: bool = True, max_steps: int = 90) -> Problem:
    """Tiger as a benchmark problem (exact two-particle belief, uniform prior)."""
    return Problem(
        name="tiger",
        model=tiger_model(episodic),
        initial_belief=_initial_belief,
        sample_state=_sample_state,
        max_steps=max_steps,
    )
