"""The closed loop: world -> pose history -> intent/style inference -> planner -> world.

One episode is a `LoopState` pytree advanced by `loop_step` (unbatched); `run_chunk`
scans it over a fixed number of 0.25 s steps for a whole batch of episodes (by
`lax.map` or `jax.vmap`, see `BATCH_MODES`), jitted once per (planner, world config,
chunk length) and split over the local devices along the batch axis. A host loop calls
chunks until every episode of the batch is done, so finished batches stop early and
progress can be shown.

Start of an episode: the classifiers need 5 poses (1 s of deltas). At reset every
vehicle's history is filled as if it had driven the second before at its initial speed
in its initial lane (constant velocity), which is what an observer arriving on the
scene would have to assume; the style filter starts from the classifier's prior.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from cidjax.inference import bayes_filter
from cidjax.inference.online import Classifiers, init_filter_state, online_step
from cidjax.interface import EgoCommand
from cidjax.planning import Planner, PlannerInputs
from cidjax.types import HISTORY_STEPS, STEP_SECONDS
from cidjax.world import env as world_env
from cidjax.world.config import WorldConfig
from cidjax.world.types import ScenarioParams, StepOutput, WorldState

INFERENCE_POSES = HISTORY_STEPS + 1
"""Poses the classifiers read: 4 deltas need 5 positions."""


@flax.struct.dataclass
class LoopState:
    """One episode of the closed loop (unbatched; V vehicles, index 0 = ego).

    Attributes:
      world: the world state.
      history_x, history_y: f32[5, V] m, the last 5 observed positions, oldest first.
      history_valid: bool[5, V].
      filter: the style Bayes filter state (`f32[V, 4]` log-belief).
      planner: the planner's per-episode state.
      decisions: int32[] decisions made while the episode ran.
      lane_changes: int32[] executed LEFT/RIGHT actions while the episode ran.
    """

    world: WorldState
    history_x: jax.Array
    history_y: jax.Array
    history_valid: jax.Array
    filter: bayes_filter.FilterState
    planner: Any
    decisions: jax.Array
    lane_changes: jax.Array


@flax.struct.dataclass
class LoopFrame:
    """What one step of the loop records (unbatched), for animations and checks.

    Attributes:
      x, y, heading, speed, accel: f32[V] after the step; valid: bool[V];
      intent, style: int32[V] ground truth after the step;
      action: int32[] the action decided at this step; executed: bool[];
      intent_probs: f32[V, 3], style_probs: f32[V, 4] the beliefs the planner was given;
      ego_collision, exo_collision, alive: bool[]; time_s: f32[] after the step.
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
    intent_probs: jax.Array
    style_probs: jax.Array
    ego_collision: jax.Array
    exo_collision: jax.Array
    alive: jax.Array


def init_loop(
    key: jax.Array,
    scenario: ScenarioParams,
    world_config: WorldConfig,
    planner: Planner,
    classifiers: Classifiers,
) -> LoopState:
    """Reset the world and the inference state of one episode (unbatched)."""
    world = world_env.reset(key, scenario, world_config)
    back = STEP_SECONDS * jnp.arange(INFERENCE_POSES - 1, -1, -1, dtype=jnp.float32)
    history_x = world.x[None, :] - back[:, None] * world.speed[None, :]
    history_y = jnp.broadcast_to(world.y, history_x.shape)
    history_valid = jnp.broadcast_to(world.valid, history_x.shape)
    return LoopState(
        world=world,
        history_x=history_x,
        history_y=history_y,
        history_valid=history_valid,
        filter=init_filter_state(classifiers, world.x.shape[0]),
        planner=planner.init(world.road),
        decisions=jnp.int32(0),
        lane_changes=jnp.int32(0),
    )


def loop_step(
    key: jax.Array,
    state: LoopState,
    world_config: WorldConfig,
    planner: Planner,
    classifiers: Classifiers,
) -> tuple[LoopState, LoopFrame]:
    """One 0.25 s step: infer beliefs from the history, decide, step the world (unbatched).

    A finished episode is left unchanged (the world step is a no-op on it, and the
    inference and planner states are frozen too).
    """
    k_plan, k_world = jax.random.split(key)
    road = state.world.road
    filt, intent_probs, style_probs = online_step(
        classifiers, state.filter, state.history_x, state.history_y, state.history_valid, road
    )
    obs = world_env.observe(state.world)
    inputs = PlannerInputs(
        obs=obs,
        history_x=state.history_x[-HISTORY_STEPS:],
        history_y=state.history_y[-HISTORY_STEPS:],
        history_valid=state.history_valid[-HISTORY_STEPS:],
        intent_probs=intent_probs,
        style_probs=style_probs,
    )
    command, planner_state, _ = planner.act(k_plan, state.planner, inputs)
    command = EgoCommand(
        action=jnp.asarray(command.action, jnp.int32),
        speed_mode=jnp.asarray(command.speed_mode, jnp.int32),
        speed_value=jnp.asarray(command.speed_value, jnp.float32),
    )
    world, out = world_env.step(k_world, state.world, command, world_config)
    alive = out.alive
    lane_change = (command.action != 0) & out.action_executed
    new = LoopState(
        world=world,
        history_x=jnp.concatenate([state.history_x[1:], world.x[None]]),
        history_y=jnp.concatenate([state.history_y[1:], world.y[None]]),
        history_valid=jnp.concatenate([state.history_valid[1:], world.valid[None]]),
        filter=filt,
        planner=planner_state,
        decisions=state.decisions + alive.astype(jnp.int32),
        lane_changes=state.lane_changes + (alive & lane_change).astype(jnp.int32),
    )
    # Freeze everything but the (already frozen) world once the episode is over.
    new = jax.tree.map(lambda a, b: jnp.where(alive, a, b), new, state.replace(world=world))
    frame = _frame(world, command, out, intent_probs, style_probs)
    return new, frame


def _frame(world: WorldState, command: EgoCommand, out: StepOutput, intent_p, style_p):
    return LoopFrame(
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
        intent_probs=intent_p,
        style_probs=style_p,
        ego_collision=out.ego_collision,
        exo_collision=out.exo_collision,
        alive=out.alive,
    )


@functools.partial(jax.jit, static_argnames=("world_config", "planner"))
def init_batch(keys, scenarios, world_config: WorldConfig, planner: Planner, classifiers):
    """`init_loop` vmapped over keys [B] and scenarios [B, ...]."""
    init = functools.partial(
        init_loop, world_config=world_config, planner=planner, classifiers=classifiers
    )
    return jax.vmap(init)(keys, scenarios)


BATCH_MODES = ("map", "vmap")
"""How `run_chunk` runs the episodes of a batch on one device: "map" (`lax.map`, one
after another inside one computation) or "vmap" (all at once; planners with a
`batch_axis` field, the search planners, then search in lockstep, see
`cidjax.despot.SearchParams.batch_axis`)."""

EPISODE_AXIS = "episodes"
"""The vmap axis name of a "vmap" batch (the search planners' `batch_axis`)."""


def lockstep_planner(planner: Planner, axis_name: str) -> Planner:
    """`planner` set up to run under `jax.vmap(..., axis_name=axis_name)`: a planner with
    a `batch_axis` field (the search planners) gets it; any other is returned as is."""
    if "batch_axis" in getattr(planner, "__dataclass_fields__", {}):
        return dataclasses.replace(planner, batch_axis=axis_name)
    return planner


@functools.partial(
    jax.jit,
    static_argnames=("world_config", "planner", "num_steps", "record", "batch_mode"),
    donate_argnums=1,
)
def run_chunk(
    keys: jax.Array,
    states: LoopState,
    classifiers: Classifiers,
    world_config: WorldConfig,
    planner: Planner,
    num_steps: int,
    record: bool = False,
    batch_mode: str = "map",
) -> tuple[LoopState, LoopFrame | None]:
    """Advance a batch of episodes by `num_steps` steps.

    Args:
      keys: [B, num_steps] PRNG keys, one per episode and step (see `step_keys`).
      states: a batched `LoopState` (leading axis B).
      record: also return the `LoopFrame`s, stacked as [B, num_steps, ...].
      batch_mode: one of `BATCH_MODES`. With several local devices the batch is split
        over them (`jax.shard_map`) and each device runs its share this way.
    """
    if batch_mode not in BATCH_MODES:
        raise ValueError(f"batch_mode must be one of {BATCH_MODES}, got {batch_mode!r}")

    def one_episode(episode_keys, state, planner=planner):
        def body(st, k):
            st, frame = loop_step(k, st, world_config, planner, classifiers)
            return st, frame if record else None

        return jax.lax.scan(body, state, episode_keys)

    def local_batch(local_keys, local_states):
        if batch_mode == "vmap":
            lockstep = functools.partial(
                one_episode, planner=lockstep_planner(planner, EPISODE_AXIS)
            )
            return jax.vmap(lockstep, axis_name=EPISODE_AXIS)(local_keys, local_states)
        return jax.lax.map(lambda args: one_episode(*args), (local_keys, local_states))

    mesh = device_mesh()
    if mesh is None:
        return local_batch(keys, states)
    spec = PartitionSpec("batch")
    # Episodes never talk to each other (no collectives), so the varying-axis type check,
    # which trips over scans whose carries start from constants (the LSTM), is not needed.
    split = jax.shard_map(
        local_batch, mesh=mesh, in_specs=(spec, spec), out_specs=spec, check_vma=False
    )
    return split(keys, states)


def step_keys(episode_keys: jax.Array, start_step: int, num_steps: int) -> jax.Array:
    """Keys [B, num_steps] of steps `start_step ..` of each episode, by `fold_in`, so an
    episode's randomness depends only on its own key and the step index (not on the
    batch it ran in, nor the chunking)."""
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


def shard_batch(tree, sharding: NamedSharding | None):
    """Place every leaf's leading (batch) axis on the devices of `sharding`."""
    if sharding is None:
        return tree
    return jax.device_put(tree, sharding)
