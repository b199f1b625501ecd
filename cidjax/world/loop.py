"""Episodes: an agent drives the ego through the world, written once.

One episode is an `EpisodeState` (the world state, the agent's state and two counters)
advanced by `step_episode` (unbatched): the agent sees `observe(world)`, answers with an
`EgoCommand`, the world steps. `run_steps` scans it over a fixed number of 0.25 s steps,
`rollout` runs a whole episode and returns its `EpisodeRecord`, and `run_chunk` /
`rollout_batch` do the same for a batch (`over_episodes`: `lax.map` or `vmap`, split
over the local devices along the batch axis).

Any agent works (`cidjax.interface.AgentProtocol`: `init(road, key)`,
`act(key, state, obs)`; a bare `policy_fn(key, obs)` is wrapped), and the world never
looks inside it. The agent is a pytree argument: its arrays (e.g. classifier weights)
are traced, its static settings (e.g. the planner) live in its tree structure.

Randomness: each step's key is split into the agent's and the world's; `rollout` draws
the reset key and the step keys from one key, `run_chunk` is handed per-step keys
(`step_keys`: `fold_in(episode_key, step)`, so that an episode's randomness depends only
on its own key and the step index, not on the batch or the chunking).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from cidjax.interface import LANE_KEEP_AGENT, AgentProtocol, EgoCommand, PolicyFn, as_agent
from cidjax.types import Action
from cidjax.world import env
from cidjax.world.config import WorldConfig
from cidjax.world.types import EpisodeRecord, ScenarioParams, WorldState

AGENT_INIT_SALT = 0xA6E17
"""`fold_in(reset_key, AGENT_INIT_SALT)` is the key of the agent's `init`."""

BATCH_MODES = ("map", "vmap")
"""How a batch of episodes runs on one device: "map" (`lax.map`, one after another
inside one computation, or `chunk_size` at a time; best on a CPU) or "vmap" (all at
once; agents with a `lockstep` method, the search planners, then search in lockstep,
see `cidjax.despot.SearchParams.batch_axis`). Results are the same."""

EPISODE_AXIS = "episodes"
"""The vmap axis name of a "vmap" batch (what `lockstep` agents synchronise over)."""


@flax.struct.dataclass
class EpisodeState:
    """One running episode (unbatched).

    Attributes:
      world: the world state.
      agent: the agent's state (frozen once the episode is over).
    """

    world: WorldState
    agent: Any


@flax.struct.dataclass
class Frame:
    """What one step records (unbatched; V vehicles): the world after the step and the
    decision that led to it.

    Attributes:
      time_s: f32[] s; x, y, heading, speed, accel: f32[V]; valid: bool[V];
        intent, style: int32[V] ground truth; all after the step.
      action: int32[] the action decided before the step; executed: bool[].
      ego_collision, exo_collision: bool[] overlaps during the step.
      alive: bool[] the episode was running when the step started.
      info: the agent's info dict of that decision.
    """

    time_s: jax.Array
    x: jax.Array
    y: jax.Array
    heading: jax.Array
    speed: jax.Array
    accel: jax.Array
    valid: jax.Array
    intent: jax.Array
    style: jax.Array
    action: jax.Array
    executed: jax.Array
    ego_collision: jax.Array
    exo_collision: jax.Array
    alive: jax.Array
    info: dict


def start_episode(
    key: jax.Array, scenario: ScenarioParams, config: WorldConfig, agent: AgentProtocol
) -> EpisodeState:
    """Reset the world with `key` and the agent for its road (unbatched)."""
    world = env.reset(key, scenario, config)
    return EpisodeState(world=world, agent=init_agent(key, world, agent))


def init_agent(key: jax.Array, world: WorldState, agent: AgentProtocol) -> Any:
    """The agent's state at the start of the episode reset with `key` into `world`."""
    return agent.init(world.road, jax.random.fold_in(key, AGENT_INIT_SALT))


def step_episode(
    key: jax.Array,
    state: EpisodeState,
    config: WorldConfig,
    agent: AgentProtocol,
    skip_finished: bool = True,
) -> tuple[EpisodeState, Frame]:
    """One 0.25 s step: the agent decides on what it observes, the world steps.

    A finished episode is left unchanged: the world step is a no-op on it, and the
    agent's state and the counters are frozen too. With `skip_finished` the agent is not
    even asked (`lax.cond`; its command and info are zeros, which the record never shows):
    a batch run one episode after another (`lax.map`) then spends no search on the
    episodes that ended before the others. Under `vmap` a cond runs both branches, so the
    "vmap" batch mode turns it off.
    """
    k_agent, k_world = jax.random.split(key)
    obs = env.observe(state.world)

    def decide(_):
        return agent.act(k_agent, state.agent, obs)

    if skip_finished:
        shapes = jax.eval_shape(decide, None)

        def idle(_):
            command, _, info = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
            return command, state.agent, info

        command, agent_state, info = jax.lax.cond(state.world.done, idle, decide, None)
    else:
        command, agent_state, info = decide(None)
    command = EgoCommand(
        action=jnp.asarray(command.action, jnp.int32),
        speed_mode=jnp.asarray(command.speed_mode, jnp.int32),
        speed_value=jnp.asarray(command.speed_value, jnp.float32),
    )
    world, out = env.step(k_world, state.world, command, config)
    alive = out.alive
    new = EpisodeState(
        world=world,
        agent=jax.tree.map(lambda a, b: jnp.where(alive, a, b), agent_state, state.agent),
    )
    frame = Frame(
        time_s=world.time_s,
        x=world.x,
        y=world.y,
        heading=world.heading,
        speed=world.speed,
        accel=world.accel,
        valid=world.valid,
        intent=world.intent,
        style=world.style,
        action=command.action,
        executed=out.action_executed,
        ego_collision=out.ego_collision,
        exo_collision=out.exo_collision,
        alive=alive,
        info=info,
    )
    return new, frame


def run_steps(
    keys: jax.Array,
    state: EpisodeState,
    config: WorldConfig,
    agent: AgentProtocol,
    record: bool = True,
    skip_finished: bool = True,
) -> tuple[EpisodeState, Frame | None]:
    """`step_episode` scanned over `keys` [n] (unbatched); the frames stacked [n, ...]
    when `record`, else None."""

    def body(st, k):
        st, frame = step_episode(k, st, config, agent, skip_finished)
        return st, frame if record else None

    return jax.lax.scan(body, state, keys)


def _hold_after_end(values: jax.Array, alive: jax.Array) -> jax.Array:
    """`values` [T, ...] with the rows after the last alive one set to that row's value."""
    last_alive = jnp.max(jnp.where(alive, jnp.arange(alive.shape[0]), 0))
    mask = alive.reshape(alive.shape + (1,) * (values.ndim - 1))
    return jnp.where(mask, values, values[last_alive])


def episode_record(initial: WorldState, frames: Frame, final: WorldState) -> EpisodeRecord:
    """The `EpisodeRecord` of an episode from its reset state, its frames [T - 1] and its
    final world state (unbatched; T = steps + 1 rows, row 0 = the reset state)."""
    alive = jnp.concatenate([jnp.ones(1, bool), frames.alive])

    def rows(first, name: str) -> jax.Array:
        return jnp.concatenate([jnp.asarray(first)[None], getattr(frames, name)])

    def decided(first, name: str) -> jax.Array:
        """Row t = the value decided on row t's observation (held after the end)."""
        held = _hold_after_end(rows(first, name), alive)
        return jnp.concatenate([held[1:], held[-1:]])

    def collision(name: str) -> jax.Array:
        return _hold_after_end(rows(False, name), alive)

    info = jax.tree.map(
        lambda a: jnp.concatenate([_hold_after_end(a, frames.alive), a[-1:]]), frames.info
    )
    return EpisodeRecord(
        road=initial.road,
        time_s=rows(initial.time_s, "time_s"),
        x=rows(initial.x, "x"),
        y=rows(initial.y, "y"),
        heading=rows(initial.heading, "heading"),
        speed=rows(initial.speed, "speed"),
        accel=rows(initial.accel, "accel"),
        length=initial.length,
        width=initial.width,
        valid=rows(initial.valid, "valid"),
        alive=alive,
        intent=rows(initial.intent, "intent"),
        style=rows(initial.style, "style"),
        ego_action=decided(jnp.int32(Action.LANE_KEEP), "action"),
        action_executed=decided(True, "executed"),
        ego_collision=collision("ego_collision"),
        exo_collision=collision("exo_collision"),
        outcome=final.outcome,
        travel_time_s=final.travel_time_s,
        info=info,
    )


def _episode(
    key, scenario, agent, config: WorldConfig, num_steps: int, skip_finished: bool = True
) -> EpisodeRecord:
    k_reset, k_run = jax.random.split(key)
    state = start_episode(k_reset, scenario, config, agent)
    keys = jax.random.split(k_run, num_steps)
    final, frames = run_steps(keys, state, config, agent, skip_finished=skip_finished)
    assert frames is not None  # run_steps records by default
    return episode_record(state.world, frames, final.world)


_rollout = jax.jit(_episode, static_argnames=("config", "num_steps"))


def rollout(
    key: jax.Array,
    scenario: ScenarioParams,
    config: WorldConfig,
    agent: AgentProtocol | PolicyFn = LANE_KEEP_AGENT,
    num_steps: int | None = None,
) -> EpisodeRecord:
    """Reset and run one episode for `num_steps` steps (default: up to the time limit).

    `agent` drives the ego (an agent, or a bare `policy_fn(key, obs) -> EgoCommand`; the
    default keeps its lane). The record has T = num_steps + 1 rows (row 0 = reset) and
    the agent's info per row. Unbatched and jitted; for a batch use `rollout_batch`.
    """
    num_steps = config.max_steps if num_steps is None else int(num_steps)
    return _rollout(key, scenario, as_agent(agent), config, num_steps)


def over_episodes(
    fn: Callable[..., Any],
    *batched_args: Any,
    batch_mode: str = "vmap",
    chunk_size: int | None = None,
) -> Any:
    """`fn` (unbatched) applied over the leading (episode) axis of `batched_args`.

    "vmap" runs all episodes at once (named axis `EPISODE_AXIS`); "map" runs them one
    after another (`lax.map`), or `chunk_size` at a time. With several local devices
    the batch is split over them (`jax.shard_map`), each device running its share so.
    Use inside jit.
    """
    if batch_mode not in BATCH_MODES:
        raise ValueError(f"batch_mode must be one of {BATCH_MODES}, got {batch_mode!r}")

    def local(*args):
        if batch_mode == "vmap":
            return jax.vmap(fn, axis_name=EPISODE_AXIS)(*args)
        return jax.lax.map(lambda a: fn(*a), args, batch_size=chunk_size)

    mesh = device_mesh()
    if mesh is None:
        return local(*batched_args)
    spec = PartitionSpec("batch")
    # Episodes never talk to each other (no collectives), so the varying-axis type check,
    # which trips over scans whose carries start from constants (the LSTM), is not needed.
    split = jax.shard_map(local, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
    return split(*batched_args)


def lockstep(agent: AgentProtocol, batch_mode: str) -> AgentProtocol:
    """`agent` set up for `batch_mode`: under "vmap" an agent with a `lockstep(axis_name)`
    method (the search planners' agents) gets the episode axis; any other is as is."""
    if batch_mode == "vmap" and hasattr(agent, "lockstep"):
        return agent.lockstep(EPISODE_AXIS)
    return agent


@functools.partial(jax.jit, static_argnames=("config", "num_steps", "chunk_size"))
def _rollout_batch(keys, scenarios, agent, config, num_steps, chunk_size):
    batch_mode = "vmap" if chunk_size is None or chunk_size >= keys.shape[0] else "map"
    run = functools.partial(
        _episode,
        agent=lockstep(agent, batch_mode),
        config=config,
        num_steps=num_steps,
        skip_finished=batch_mode == "map",
    )
    return over_episodes(run, keys, scenarios, batch_mode=batch_mode, chunk_size=chunk_size)


def rollout_batch(
    keys: jax.Array,
    scenarios: ScenarioParams,
    config: WorldConfig,
    agent: AgentProtocol | PolicyFn = LANE_KEEP_AGENT,
    num_steps: int | None = None,
    chunk_size: int | None = None,
) -> EpisodeRecord:
    """`rollout` over keys [B] and scenarios (leading axis B). Fields gain [B].

    `chunk_size=None` vmaps all B at once (best on an accelerator). On a CPU a chunk of
    about 64 episodes (`lax.map` with that batch size) keeps the working set in cache;
    the results are the same (`over_episodes`).
    """
    num_steps = config.max_steps if num_steps is None else int(num_steps)
    chunk_size = None if chunk_size is None else int(chunk_size)
    return _rollout_batch(keys, scenarios, as_agent(agent), config, num_steps, chunk_size)


@functools.partial(jax.jit, static_argnames=("config",))
def _reset_batch(keys: jax.Array, scenarios: ScenarioParams, config: WorldConfig) -> WorldState:
    return jax.vmap(functools.partial(env.reset, config=config))(keys, scenarios)


@jax.jit
def _init_agents(keys: jax.Array, worlds: WorldState, agent: AgentProtocol) -> Any:
    return jax.vmap(functools.partial(init_agent, agent=agent))(keys, worlds)


def start_batch(
    keys: jax.Array, scenarios: ScenarioParams, agent: AgentProtocol, config: WorldConfig
) -> EpisodeState:
    """`start_episode` over keys [B] and scenarios [B, ...] (place the result on the
    devices with `shard_batch`). The world's reset and the agents' init are compiled
    apart, so that the reset (a few seconds of compiling) is compiled once per world
    and batch size, not once per agent."""
    worlds = _reset_batch(keys, scenarios, config)
    return EpisodeState(world=worlds, agent=_init_agents(keys, worlds, agent))


@functools.partial(jax.jit, static_argnames=("config", "record", "batch_mode"), donate_argnums=1)
def run_chunk(
    keys: jax.Array,
    states: EpisodeState,
    agent: AgentProtocol,
    config: WorldConfig,
    record: bool = False,
    batch_mode: str = "map",
) -> tuple[EpisodeState, Frame | None]:
    """Advance a batch of episodes by n steps (`states` is donated).

    Args:
      keys: [B, n] PRNG keys, one per episode and step (see `step_keys`).
      states: a batched `EpisodeState` (leading axis B).
      agent: the (unbatched) agent every episode is driven by.
      record: also return the `Frame`s, stacked as [B, n, ...].
      batch_mode: one of `BATCH_MODES`.
    """
    run = functools.partial(
        run_steps,
        config=config,
        agent=lockstep(agent, batch_mode),
        record=record,
        skip_finished=batch_mode == "map",
    )
    return over_episodes(run, keys, states, batch_mode=batch_mode)


def step_keys(episode_keys: jax.Array, start_step: int, num_steps: int) -> jax.Array:
    """Keys [B, num_steps] of steps `start_step ..` of each episode, by `fold_in`."""
    steps = jnp.arange(start_step, start_step + num_steps)
    return jax.vmap(lambda k: jax.vmap(lambda s: jax.random.fold_in(k, s))(steps))(episode_keys)


def device_mesh() -> Mesh | None:
    """A 1-D mesh ("batch") over the local devices; None with one device."""
    devices = jax.local_devices()
    if len(devices) == 1:
        return None
    return Mesh(np.asarray(devices), ("batch",))


def batch_sharding(batch: int) -> NamedSharding | None:
    """Sharding of a batch axis over the local devices; None with one device."""
    mesh = device_mesh()
    if mesh is None:
        return None
    if batch % mesh.size:
        raise ValueError(f"batch size {batch} must be a multiple of {mesh.size} devices")
    return NamedSharding(mesh, PartitionSpec("batch"))


def shard_batch(tree: Any, sharding: NamedSharding | None) -> Any:
    """Place every leaf's leading (batch) axis on the devices of `sharding`."""
    if sharding is None:
        return tree
    return jax.device_put(tree, sharding)
