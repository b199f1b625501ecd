"""The planners of the paper built on the CID model, behind `cidjax.planning.Planner`.

- ``cid``: IS-DESPOT on the CID model with the inferred beliefs (paper IV-C).
- ``cid-despot``: the same without importance sampling (plain DESPOT; an ablation).
- ``pessimistic``: CID believing every exo-vehicle BOTH_ERRATIC (paper V-A-3).
- ``optimistic``: CID believing every exo-vehicle NORMAL (paper V-A-4).
- ``max-likelihood``: the most likely intent and style per vehicle; each legal action is
  forward-simulated (noise-free, then lane keep) and the best return wins (paper V-A-5).

All hand the world the lane action plus the model's ego speed rule (eq. 3 with a
d_safe that grows with the believed erratic-ness of the leader; `SAFE_DISTANCE`, or
`TARGET_SPEED` when the leader is a laterally erratic car in the next lane), so that
CID's caution near erratic drivers reaches the world. Unbatched; jit/vmap the `act`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp

from cidjax.cid import belief as belief_lib
from cidjax.cid import model as cid_model
from cidjax.cid.config import CONFIG_DIR, CIDConfig, load_config, with_settings
from cidjax.planning import PlannerInputs, check_input_shapes, register_planner
from cidjax.road import lane_index
from cidjax.types import NUM_ACTIONS, NUM_STYLES, Action, Style

DEFAULT_CONFIG = CIDConfig()
BELIEF_MODES = ("inferred", "pessimistic", "optimistic")
"""Where a CID planner's style belief comes from."""


def planner_beliefs(mode: str | jax.Array, inputs: PlannerInputs) -> tuple[jax.Array, jax.Array]:
    """(intent_probs f32[V, 3], style_probs f32[V, 4]) a planner plans with.

    `mode`: a name of `BELIEF_MODES` or its index (int32[], may be traced).
    "inferred": the inputs' beliefs; "pessimistic"/"optimistic": the inferred intents and
    every vehicle BOTH_ERRATIC / NORMAL.
    """
    index = BELIEF_MODES.index(mode) if isinstance(mode, str) else mode
    v = inputs.style_probs.shape[0]
    fixed = jnp.stack(
        [
            inputs.style_probs,
            jnp.broadcast_to(jax.nn.one_hot(Style.BOTH_ERRATIC, NUM_STYLES), (v, NUM_STYLES)),
            jnp.broadcast_to(jax.nn.one_hot(Style.NORMAL, NUM_STYLES), (v, NUM_STYLES)),
        ]
    )
    return inputs.intent_probs, fixed[index]


def _as_despot(out: cid_model.ModelStep):
    """The CID model's step output as the solver's `StepOutput`."""
    from cidjax.despot import StepOutput

    return StepOutput(
        state=out.state, reward=out.reward, obs=out.obs_key, terminal=out.state.terminal
    )


@functools.lru_cache(maxsize=64)
def despot_model(config: CIDConfig):
    """The CID POMDP in the solver's `cidjax.despot.Model` protocol: every function takes
    the decision's `CIDParams` first (built once per config, cached: a static constant)."""
    from cidjax.despot import Model

    def step(params, state, action, key):
        return _as_despot(cid_model.step(config, params, key, state, action))

    def proposal_step(params, state, action, key):
        out = cid_model.step(config, params, key, state, action, params.use_importance)
        return _as_despot(out), out.weight_ratio

    def default_policy(params, state, obs, key):
        del obs, key
        return cid_model.default_action(config, params, state)

    return Model(
        num_actions=NUM_ACTIONS,
        discount=config.discount,
        step=step,
        upper_bound=functools.partial(cid_model.upper_bound, config),
        default_policy=default_policy,
        leaf_value=functools.partial(cid_model.leaf_value, config),
        legal_actions=functools.partial(cid_model.legal_actions, config),
        proposal_step=proposal_step,
        name="cid",
    )


def _command(config, params, root, action) -> tuple[Any, jax.Array]:
    """The `EgoCommand` for `action` from the root and the eq. 3 end speed it implies.

    `root` is the most likely state (each exo-vehicle's most likely intent), not one
    sampled scenario: a car most likely merging into the ego's lane is its leader at
    every step, not at the steps whose first sample says so.

    The speed rule is the model's ego rule: when the ego's leader is one the world's ego
    controller also follows (in its current or target lane), `SAFE_DISTANCE` with the
    belief-dependent d_safe, so that the world keeps its own fine-grained TTC loop;
    when it is a laterally erratic car in a neighbouring lane (which the world's
    controller ignores), `TARGET_SPEED` with the model's end speed.
    """
    from cidjax.interface import EgoCommand, SpeedMode

    action = jnp.asarray(action, jnp.int32)
    state = root.replace(
        target_lane=root.target_lane.at[0].set(cid_model.ego_target_lane(params, root, action))
    )
    v1, leader, d_safe = cid_model.end_speeds(config, params, state)
    lanes = lane_index(params.road, state.y)
    leader_lane = lanes[jnp.maximum(leader.index[0], 0)]
    followed = (
        (leader.index[0] < 0) | (leader_lane == lanes[0]) | (leader_lane == state.target_lane[0])
    )
    command = EgoCommand(
        action=action,
        speed_mode=jnp.where(followed, SpeedMode.SAFE_DISTANCE, SpeedMode.TARGET_SPEED).astype(
            jnp.int32
        ),
        speed_value=jnp.where(followed, d_safe[0], v1[0]).astype(jnp.float32),
    )
    return command, v1[0]


@flax.struct.dataclass
class CIDPlanner:
    """(IS-)DESPOT on the CID model; `belief` picks inferred / pessimistic / optimistic.

    A pytree: `config` and `batch_axis` are static, `belief` (int32[], an index of
    `BELIEF_MODES`) and `use_importance` (bool[]) are traced, so `cid`, `cid-despot`,
    `pessimistic` and `optimistic` with the same settings share one compiled program.
    Build it with `CIDPlanner.create`; `config.use_importance` of a planner is always
    True (the program holds the proposal path; the traced flag chooses it).

    `info`: action, q_lower/q_upper f32[3] (root action bounds), root_lower, root_upper,
    root_default (`SearchOutput`: a pruned root may have root_lower > root_upper),
    num_trials, num_nodes, num_expansions, max_depth_reached, capacity_exhausted,
    target_speed (m/s), weight_sum (root scenario weights' sum; 1 in expectation).
    `batch_axis`: the vmap axis name when `act` runs vmapped over a batch of decisions;
    the searches then run in lockstep (`SearchParams.batch_axis`; same decisions).
    """

    belief: jax.Array
    use_importance: jax.Array
    config: CIDConfig = flax.struct.field(pytree_node=False, default=DEFAULT_CONFIG)
    batch_axis: str | None = flax.struct.field(pytree_node=False, default=None)

    @classmethod
    def create(
        cls,
        config: CIDConfig | None = None,
        belief: str = "inferred",
        batch_axis: str | None = None,
    ) -> CIDPlanner:
        """A planner with `config` (its `use_importance` becomes the traced flag) and the
        belief mode `belief`, one of `BELIEF_MODES`."""
        if belief not in BELIEF_MODES:
            raise ValueError(f"CIDPlanner belief must be one of {BELIEF_MODES}, got {belief!r}")
        config = CIDConfig() if config is None else config
        if not isinstance(config, CIDConfig):
            raise ValueError(f"CIDPlanner.config must be a CIDConfig, got {config!r}")
        return cls(
            belief=jnp.int32(BELIEF_MODES.index(belief)),
            use_importance=jnp.bool_(config.use_importance),
            config=dataclasses.replace(config, use_importance=True),
            batch_axis=batch_axis,
        )

    @property
    def belief_mode(self) -> str:
        """The belief mode's name (host side; not under a trace)."""
        return BELIEF_MODES[int(self.belief)]

    def __repr__(self) -> str:
        """The settings as a user gave them (a run's fingerprint holds this)."""
        try:
            belief, use_importance = repr(self.belief_mode), repr(bool(self.use_importance))
        except (TypeError, jax.errors.ConcretizationTypeError):  # under a trace
            belief, use_importance = repr(self.belief), repr(self.use_importance)
        return (
            f"CIDPlanner(belief={belief}, use_importance={use_importance}, "
            f"config={self.config!r}, batch_axis={self.batch_axis!r})"
        )

    def init(self, road) -> tuple:
        """Stateless: beliefs come in with the inputs every step."""
        del road
        return ()

    def act(self, key: jax.Array, planner_state: Any, inputs: PlannerInputs):
        """One decision (unbatched): sample K scenarios from the belief, search, command."""
        from cidjax.despot import search

        check_input_shapes(inputs)
        config = self.config
        inputs = belief_lib.nearest_vehicles(inputs, config.max_exo_vehicles)
        intent_probs, style_probs = planner_beliefs(self.belief, inputs)
        params = belief_lib.make_params(config, inputs, style_probs, self.use_importance)
        k_belief, k_search = jax.random.split(key)
        states, weights = belief_lib.sample_scenarios(
            k_belief, config, inputs, params, intent_probs, style_probs, self.use_importance
        )
        sp = dataclasses.replace(config.search, batch_axis=self.batch_axis)
        out = search(k_search, despot_model(config), sp, params, states, weights)
        root = belief_lib.root_state(
            inputs,
            params,
            jnp.argmax(intent_probs, -1).astype(jnp.int32),
            jnp.argmax(style_probs, -1).astype(jnp.int32),
        )
        action = keep_lane_unless_better(out.action, out.q_lower, config.lane_change_margin)
        command, target = _command(config, params, root, action)
        info = {
            "action": action,
            "q_lower": out.q_lower,
            "q_upper": out.q_upper,
            "root_lower": out.root_lower,
            "root_upper": out.root_upper,
            "root_default": out.root_default,
            "num_trials": out.num_trials,
            "num_nodes": out.num_nodes,
            "num_expansions": out.num_expansions,
            "max_depth_reached": out.max_depth_reached,
            "capacity_exhausted": out.capacity_exhausted,
            "target_speed": target,
            "weight_sum": jnp.sum(weights),
        }
        return command, planner_state, info


def keep_lane_unless_better(action: jax.Array, q_lower: jax.Array, margin: float) -> jax.Array:
    """int32[]: the search's `action`, or LANE_KEEP when that lane change's lower bound
    (`q_lower` f32[3]) is not at least `margin` above LANE_KEEP's.

    Hysteresis against weaving: with a few trials the root bounds of the three actions
    on an open road differ by noise (1-2 reward units), and picking the best each step
    started and reversed lane changes every 0.25 s.
    """
    keep = jnp.int32(Action.LANE_KEEP)
    better = q_lower[action] >= q_lower[keep] + margin
    return jnp.where((action == keep) | better, action, keep).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class MaxLikelihoodPlanner:
    """Forward simulation from the single most likely state (paper V-A-5).

    Each legal action is simulated noise-free for one step and then with lane keep for
    `depth - 1` steps; the highest discounted return wins. `info`: action, returns f32[3]
    (-inf for illegal actions), target_speed (m/s).
    """

    config: CIDConfig = CIDConfig()

    def init(self, road) -> tuple:
        """Stateless."""
        del road
        return ()

    def act(self, key: jax.Array, planner_state: Any, inputs: PlannerInputs):
        """One decision (unbatched); `key` is unused (the simulation is deterministic)."""
        del key
        check_input_shapes(inputs)
        config = self.config
        inputs = belief_lib.nearest_vehicles(inputs, config.max_exo_vehicles)
        intent = jnp.argmax(inputs.intent_probs, -1).astype(jnp.int32)
        style = jnp.argmax(inputs.style_probs, -1).astype(jnp.int32)
        params = belief_lib.make_params(config, inputs, jax.nn.one_hot(style, NUM_STYLES))
        root = belief_lib.root_state(inputs, params, intent, style)
        rng = jax.random.key(0)

        def branch(action):
            first = cid_model.step(config, params, rng, root, action, noise=False)
            rest, _ = cid_model.rollout_value(
                config, params, rng, first.state, config.depth - 1, noise=False
            )
            return first.reward + config.discount * rest

        returns = jax.vmap(branch)(jnp.arange(NUM_ACTIONS))
        legal = cid_model.legal_actions(config, params, root)
        returns = jnp.where(legal, returns, -jnp.inf)
        action = jnp.argmax(returns).astype(jnp.int32)
        command, target = _command(config, params, root, action)
        info = {"action": action, "returns": returns, "target_speed": target}
        return command, planner_state, info


def _config(name: str, overrides: dict[str, Any], **fixed: Any) -> CIDConfig:
    """The planner's config: `config=` as given, else its YAML (or cid.yaml) + overrides."""
    config = overrides.pop("config", None)
    if config is not None:
        return with_settings(config, {**overrides, **fixed}, source=f"make_planner({name!r})")
    source = name if (CONFIG_DIR / f"{name}.yaml").is_file() else "cid"
    return load_config(source, **{**overrides, **fixed})


def make_cid(**overrides: Any) -> CIDPlanner:
    """`cid`: IS-DESPOT with the inferred beliefs (settings: `CIDConfig` fields)."""
    return CIDPlanner.create(_config("cid", overrides), "inferred")


def make_cid_despot(**overrides: Any) -> CIDPlanner:
    """`cid-despot`: CID without importance sampling (plain DESPOT)."""
    return CIDPlanner.create(_config("cid", overrides, use_importance=False), "inferred")


def make_pessimistic(**overrides: Any) -> CIDPlanner:
    """`pessimistic`: CID believing every exo-vehicle BOTH_ERRATIC."""
    return CIDPlanner.create(_config("pessimistic", overrides), "pessimistic")


def make_optimistic(**overrides: Any) -> CIDPlanner:
    """`optimistic`: CID believing every exo-vehicle NORMAL."""
    return CIDPlanner.create(_config("optimistic", overrides), "optimistic")


def make_max_likelihood(**overrides: Any) -> MaxLikelihoodPlanner:
    """`max-likelihood`: forward simulation from the most likely state."""
    return MaxLikelihoodPlanner(config=_config("max-likelihood", overrides))


register_planner("cid", make_cid)
register_planner("cid-despot", make_cid_despot)
register_planner("pessimistic", make_pessimistic)
register_planner("optimistic", make_optimistic)
register_planner("max-likelihood", make_max_likelihood)
