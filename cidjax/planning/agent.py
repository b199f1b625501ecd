"""The agent: perception (pose history, online intent and style inference, the Bayes
filter of eq. 1) plus a `Planner`, behind one world-agnostic interface.

`Agent.act(key, state, observation)` is what any world calls at 4 Hz: cidjax's own
(`cidjax.world.loop`), SUMO, highway-env, a replayed log or a real car's perception.
It reads only the `cidjax.interface.Observation` (poses, speeds, sizes, the road) and
answers with an `EgoCommand`. Pure, unbatched, jit- and vmap-able; the agent is a pytree
whose leaves are the classifier weights and whose static part is the planner.

Start of an episode: the classifiers need W + 1 poses (5 for the paper's 1 s windows of
W = 4 deltas; `Classifiers.history_poses`). At the first observation every vehicle's
history is filled as if it had driven the W steps before at its observed speed in its
observed lane (constant velocity), which is what an observer arriving on the scene
would have to assume; the style filter starts from the classifier's prior. A vehicle
that appears later gets its own W + 1 poses before it is classified (its history is
marked invalid until then).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from cidjax.inference import bayes_filter
from cidjax.inference.online import Classifiers, init_filter_state, online_step
from cidjax.interface import EgoCommand, Observation
from cidjax.planning.planner import Planner, PlannerInputs, PlannerState, lockstep_planner
from cidjax.road import Road
from cidjax.types import HISTORY_STEPS, STEP_SECONDS


@flax.struct.dataclass
class AgentState:
    """What an agent remembers between decisions (unbatched; V vehicles, index 0 = ego).

    Attributes:
      history_x, history_y: f32[P, V] m, the last P observed positions, oldest first
        (P = `Agent.history_poses`, 5 for the paper's classifiers).
      history_valid: bool[P, V].
      started: bool[] whether the agent has observed anything yet.
      filter: the style Bayes filter state (`f32[V, 4]` log-belief).
      planner: the planner's per-episode state.
    """

    history_x: jax.Array
    history_y: jax.Array
    history_valid: jax.Array
    started: jax.Array
    filter: bayes_filter.FilterState
    planner: PlannerState


@dataclasses.dataclass(frozen=True)
class Agent:
    """Online inference plus a planner (a pytree: the weights traced, the rest static).

    Attributes:
      planner: a `Planner`. A planner that is itself a pytree (e.g. `CIDPlanner`, whose
        belief mode and importance flag are arrays) is part of the agent's pytree, so
        its leaves are traced and planners differing only in them share a compiled
        program; any other planner is static.
      classifiers: the intent and style classifiers (`cidjax.inference.Classifiers`).
      num_vehicles: V, the fixed number of vehicle slots of the observations (static).

    `info` of `act`: the beliefs the planner was given, `intent_probs f32[V, 3]` and
    `style_probs f32[V, 4]` (row 0, the ego, and absent vehicles hold priors).
    """

    planner: Planner
    classifiers: Classifiers
    num_vehicles: int = 12

    @property
    def history_poses(self) -> int:
        """P, the poses the agent remembers: what the classifiers' windows need (5 for
        the paper's), at least the planner's `HISTORY_STEPS`."""
        return max(self.classifiers.history_poses, HISTORY_STEPS)

    def init(self, road: Road, key: jax.Array | None = None) -> AgentState:
        """The state before the first observation of an episode on `road` (`key` unused:
        perception and the shipped planners start deterministically)."""
        del key
        shape = (self.history_poses, self.num_vehicles)
        return AgentState(
            history_x=jnp.zeros(shape, jnp.float32),
            history_y=jnp.zeros(shape, jnp.float32),
            history_valid=jnp.zeros(shape, bool),
            started=jnp.bool_(False),
            filter=init_filter_state(self.classifiers, self.num_vehicles),
            planner=self.planner.init(road),
        )

    def observe(self, state: AgentState, obs: Observation) -> AgentState:
        """`state` with `obs` pushed into the pose history (the whole history filled at
        constant velocity on the first observation)."""
        self._check(obs)
        poses = state.history_x.shape[0]
        back = STEP_SECONDS * jnp.arange(poses - 1, -1, -1, dtype=jnp.float32)
        fill_x = obs.x[None, :] - back[:, None] * obs.speed[None, :]
        fill_y = jnp.broadcast_to(obs.y, fill_x.shape)
        fill_valid = jnp.broadcast_to(obs.valid, fill_x.shape)

        def push(history, now):
            return jnp.concatenate([history[1:], now[None]])

        first = ~state.started
        return dataclasses.replace(
            state,
            history_x=jnp.where(first, fill_x, push(state.history_x, obs.x)),
            history_y=jnp.where(first, fill_y, push(state.history_y, obs.y)),
            history_valid=jnp.where(first, fill_valid, push(state.history_valid, obs.valid)),
            started=jnp.bool_(True),
        )

    def act(
        self, key: jax.Array, state: AgentState, obs: Observation
    ) -> tuple[EgoCommand, AgentState, dict[str, jax.Array]]:
        """One decision on `obs`: update the history, infer the beliefs, plan."""
        state = self.observe(state, obs)
        filt, intent_probs, style_probs = online_step(
            self.classifiers,
            state.filter,
            state.history_x,
            state.history_y,
            state.history_valid,
            obs.road,
        )
        inputs = PlannerInputs(
            obs=obs,
            history_x=state.history_x[-HISTORY_STEPS:],
            history_y=state.history_y[-HISTORY_STEPS:],
            history_valid=state.history_valid[-HISTORY_STEPS:],
            intent_probs=intent_probs,
            style_probs=style_probs,
        )
        command, planner_state, _ = self.planner.act(key, state.planner, inputs)
        state = dataclasses.replace(state, filter=filt, planner=planner_state)
        return command, state, {"intent_probs": intent_probs, "style_probs": style_probs}

    def lockstep(self, axis_name: str) -> Agent:
        """This agent set up to run under `jax.vmap(..., axis_name=axis_name)`
        (`lockstep_planner`)."""
        return dataclasses.replace(self, planner=lockstep_planner(self.planner, axis_name))

    def _check(self, obs: Observation) -> None:
        got = tuple(jnp.shape(obs.x))
        if got != (self.num_vehicles,):
            raise ValueError(
                f"Observation.x has shape {got}; this agent was built for unbatched "
                f"observations of V={self.num_vehicles} vehicle slots (pad absent vehicles "
                "with valid=False, or build the Agent with num_vehicles=V; vmap for a batch)"
            )


def _planner_is_pytree(planner: Any) -> bool:
    return not jax.tree_util.treedef_is_leaf(jax.tree.structure(planner))


def _flatten_agent(agent: Agent):
    key = jax.tree_util.GetAttrKey
    if _planner_is_pytree(agent.planner):
        children = ((key("planner"), agent.planner), (key("classifiers"), agent.classifiers))
        return children, (None, agent.num_vehicles)
    return ((key("classifiers"), agent.classifiers),), (agent.planner, agent.num_vehicles)


def _unflatten_agent(aux, children) -> Agent:
    static_planner, num_vehicles = aux
    if static_planner is None:
        planner, classifiers = children
    else:
        planner, (classifiers,) = static_planner, children
    return Agent(planner=planner, classifiers=classifiers, num_vehicles=num_vehicles)


def _flatten_agent_fast(agent: Agent):
    children, aux = _flatten_agent(agent)
    return [child for _, child in children], aux


jax.tree_util.register_pytree_with_keys(
    Agent, _flatten_agent, _unflatten_agent, _flatten_agent_fast
)


def make_agent(
    planner: Planner | str,
    classifiers: Classifiers | None = None,
    num_vehicles: int = 12,
    **overrides: Any,
) -> Agent:
    """An `Agent` around `planner` (a `Planner`, or a registered name plus keyword
    `overrides` of its settings) with `classifiers` (default: the shipped weights), for
    observations of `num_vehicles` slots (the world's `max_vehicles`)."""
    from cidjax.inference.online import load_default_classifiers
    from cidjax.planning.planner import make_planner

    if isinstance(planner, str):
        planner = make_planner(planner, **overrides)
    elif overrides:
        raise ValueError("overrides are only accepted with a planner name, not a Planner")
    if isinstance(num_vehicles, bool) or int(num_vehicles) != num_vehicles or num_vehicles < 1:
        raise ValueError(f"num_vehicles must be a positive integer, got {num_vehicles!r}")
    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    return Agent(planner=planner, classifiers=classifiers, num_vehicles=int(num_vehicles))
