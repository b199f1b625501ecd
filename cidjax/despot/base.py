"""Contracts of the generic IS-DESPOT solver: the POMDP model protocol and the search types.

A POMDP is given to the solver as a `Model`: a frozen dataclass of pure JAX functions, each
written for ONE scenario (unbatched; the solver vmaps them over scenarios and actions).

Scenarios and random streams (DESPOT's "random number sequences"): the search draws K
scenarios (a start state and a weight each) and gives scenario `k` at tree depth `d` the key
`jax.random.fold_in(jax.random.fold_in(stream_key, k), d)` (see `scenario_keys`). `step` must
be a deterministic function of (params, state, action, key), so that a scenario's whole future is
fixed by its key: the same scenario stepped with the same action at the same depth always
gives the same result, wherever it sits in the tree.

Values: `upper_bound(params, state)` and `lower_bound(params, state)` are values-to-go of
the state itself (undiscounted with respect to the state's own time; the solver multiplies
by gamma^depth and the scenario weight). A lower bound must be the value of a real policy
(one that depends only on what the agent observes) or below it; an upper bound must be at or
above the optimal value of the scenario when its future randomness is known (e.g. the MDP
value).

Parameters: every function of a `Model` takes the model's parameters `params` as its first
argument (any pytree, e.g. the per-decision quantities of a driving scene; `None` or `()`
for a model without any), as mctx's `recurrent_fn(params, ...)` does. The search entry
points take that pytree (`model_params`) and pass it through to every call, so a `Model`
is a static constant built once, and new parameter values do not retrace or recompile.

Keys: the public entry points accept typed keys (`jax.random.key`) and raw `uint32[2]`
keys (`jax.random.PRNGKey`) of JAX's default implementation; `raw_key` turns them into
raw keys, which is what the solver works with (a batch of keys is `uint32[..., 2]`).

Worked example (Tiger, see `cidjax.despot.problems.tiger` for the full model)::

    from cidjax.despot import Model, SearchParams, StepOutput, search

    def step(params, state, action, key):    # state: int32[] tiger door 0/1
        u = jax.random.uniform(key)          # this scenario's randomness at this depth
                                             # (or set Model.num_random=1: key -> f32[1])
        listen = action == 2
        hear = jnp.where(u < params["accuracy"], state, 1 - state)
        reward = jnp.where(listen, -1.0, jnp.where(action == state, -100.0, 10.0))
        return StepOutput(state, reward, jnp.where(listen, hear, 2), ~listen)

    model = Model(
        num_actions=3, discount=0.95, step=step,
        upper_bound=lambda p, s: jnp.float32(10.0),            # open the right door now
        default_policy=lambda p, s, obs, key: jnp.int32(2),    # listen forever
    )
    params = SearchParams(num_scenarios=64, max_depth=20, num_nodes=512, num_trials=50)
    model_params = {"accuracy": jnp.float32(0.85)}             # traced: no recompile
    out = search(key, model, params, model_params, root_states, root_weights)
    out.action, out.root_lower, out.root_upper, out.num_trials, out.capacity_exhausted

Importance sampling (IS-DESPOT): `proposal_step(params, state, action, key)` returns the step
drawn from a proposal q together with the ratio p/q of that transition; the solver multiplies
the scenario's weight by it and renormalises the weights under each action node to the
parent's weight. With q = p (ratio 1) the search is exactly DESPOT.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

State = Any
"""A pytree of arrays for one scenario (unbatched), e.g. `int32[2]` or a dataclass."""

Params = Any
"""The model's parameters: any pytree (arrays traced, not static), `None` or `()` if none."""

Array = jax.Array
PRNGKey = jax.Array


@struct.dataclass
class StepOutput:
    """Result of stepping one scenario one step (unbatched).

    state: next state pytree (same structure, shapes and dtypes as the input state).
    reward: f32[] immediate reward of the step.
    obs: int32[] discretised observation key; scenarios with equal keys share a child node.
    terminal: bool[] the scenario ended with this step (it leaves the tree, value 0 after).
    """

    state: State
    reward: Array
    obs: Array
    terminal: Array


StepFn = Callable[[Params, State, Array, PRNGKey], StepOutput]
"""`step(params, state, action: int32[], key) -> StepOutput`: deterministic given the key."""

ProposalStepFn = Callable[[Params, State, Array, PRNGKey], tuple[StepOutput, Array]]
"""`proposal_step(params, state, action, key) -> (StepOutput, ratio: f32[])`, ratio = p/q >= 0."""

LegalActionsFn = Callable[[Params, State], Array]
"""`legal_actions(params, state) -> bool[A]`; an action is legal at a belief node if it is legal for
every scenario there (legality should depend on observable quantities only)."""

DefaultPolicyFn = Callable[[Params, State, Array, PRNGKey], Array]
"""`default_policy(params, state, last_obs: int32[], key) -> int32[]` action of the rollout policy.

Must depend only on what the agent observes (observable state parts, the last observation)
for the rollout value to be a lower bound."""

ValueFn = Callable[[Params, State], Array]
"""`value(params, state) -> f32[]` a per-state value-to-go (upper / lower bound, leaf value)."""

BeliefPolicyFn = Callable[[Params, State, Array, Array, Array, int], Array]
"""`belief_policy(params, states, weights, sets, last_obs, num_sets) -> int32[M]`: a default policy
over particle SETS (DESPOT's belief-level default policies, e.g. its ModeStatePolicy).

states: pytree `[M, ...]`; weights: f32[M] (the scenarios' weights; 0: not in any set);
sets: int32[M], the set of each entry (a set outside `[0, num_sets)` or weight 0: in
none); last_obs: int32[M] each entry's last observation key; num_sets: a static int.
Returns each entry's action. Within a rollout from a new node, the node's running
scenarios are one set. The action of an entry must be the same for all entries of its set
with the same `last_obs` (a function of the set's entries and the observation): then the
rollout is the value of a policy the agent can execute from the node (it knows the node,
the steps taken and its last observation), hence a lower bound in DESPOT's sense. Written
with segment operations (`jax.ops.segment_sum`, ...); see `mode_state_policy`."""


ObsLikelihoodFn = Callable[[Params, State, Array, Array], Array]
"""`obs_likelihood(params, next_state, action, obs) -> f32[]` p(obs | next_state, action)."""


@dataclasses.dataclass(frozen=True)
class Model:
    """A POMDP as pure functions for one scenario (static: pass it as a static argument).

    Every function takes the model's parameters (`Params`, a pytree the search passes
    through unchanged) as its first argument; the fields below name the rest.

    num_actions: A, the number of discrete actions (int32 codes 0..A-1).
    discount: gamma in (0, 1].
    step: the simulative model, `StepFn`.
    upper_bound: optimistic value-to-go of a state, `ValueFn` (DESPOT's particle upper bound).
    default_policy: rollout policy for the lower bound, `DefaultPolicyFn`; rollouts run until
        the scenario terminates or the random stream is exhausted (depth D or
        `SearchParams.max_policy_sim_len` steps), then add `leaf_value`.
    lower_bound: a per-state lower bound `ValueFn` (DESPOT's particle lower bound, e.g.
        RockSample's "move east"); used instead of a rollout when given.
    leaf_value: value added where a rollout is cut (default 0).
    legal_actions: optional mask function, `LegalActionsFn` (default: all legal).
    proposal_step: optional importance-sampling step, `ProposalStepFn` (default: `step`, p/q=1).
    obs_likelihood: optional `ObsLikelihoodFn` for the particle filter (default: a particle
        survives when its simulated observation key equals the real one).
    belief_policy: optional `BeliefPolicyFn`, a default policy over the node's particle set
        (DESPOT's belief-level default policies). When given, rollouts use it instead of
        `default_policy` (which may then be None) and the root's default action is its
        action for the root's scenarios. Not allowed together with `lower_bound`.
    num_random: None: `step` and `default_policy` receive a PRNG key per (scenario, depth);
        an int R: they receive `random: f32[R]` uniforms in [0, 1) instead (DESPOT's random
        number streams), drawn by a cheap counter hash at search start -- several times
        faster than calling `jax.random` inside every step. The same vector reaches the
        default policy at that (scenario, depth); split its components between the two.
    name: for messages.
    """

    num_actions: int
    discount: float
    step: StepFn
    upper_bound: ValueFn
    default_policy: DefaultPolicyFn | None = None
    lower_bound: ValueFn | None = None
    leaf_value: ValueFn | None = None
    legal_actions: LegalActionsFn | None = None
    proposal_step: ProposalStepFn | None = None
    obs_likelihood: ObsLikelihoodFn | None = None
    num_random: int | None = None
    name: str = "pomdp"
    belief_policy: BeliefPolicyFn | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.num_actions, int) or self.num_actions < 1:
            raise ValueError(f"Model.num_actions must be an int >= 1, got {self.num_actions!r}")
        if not 0.0 < float(self.discount) <= 1.0:
            raise ValueError(f"Model.discount must be in (0, 1], got {self.discount!r}")
        if self.num_random is not None and (
            not isinstance(self.num_random, int) or self.num_random < 1
        ):
            raise ValueError(f"Model.num_random must be None or an int >= 1: {self.num_random!r}")
        if self.default_policy is None and self.lower_bound is None and self.belief_policy is None:
            raise ValueError(
                "Model needs a default_policy or belief_policy (rollouts) or a lower_bound"
            )
        if self.belief_policy is not None and self.lower_bound is not None:
            raise ValueError(
                "Model.belief_policy and Model.lower_bound exclude each other (a lower_bound "
                "replaces the rollouts the belief policy would drive)"
            )
        if self.belief_policy is not None and not callable(self.belief_policy):
            raise ValueError("Model.belief_policy must be callable")
        for field in ("step", "upper_bound"):
            if not callable(getattr(self, field)):
                raise ValueError(f"Model.{field} must be callable")


@dataclasses.dataclass(frozen=True)
class SearchParams:
    """Static settings of one search (names as in DESPOT, Ye et al. JAIR 2017).

    num_scenarios: K, scenarios sampled from the belief (DESPOT default 500).
    max_depth: D, search depth; also the length of each scenario's random stream
        (DESPOT default 90).
    discount: gamma; None takes the model's discount.
    pruning_constant: lambda, regularisation per action node (DESPOT default 0: no pruning).
    xi: gap constant of the weighted excess uncertainty, in (0, 1] (DESPOT default 0.95).
    num_nodes: N, static capacity of belief nodes; when an expansion would not fit, the search
        stops expanding and reports `capacity_exhausted`.
    num_trials: trials per call of `search` (deterministic budget; DESPOT itself is timed,
        see `search_for_time`).
    max_policy_sim_len: longest default-policy rollout in steps (DESPOT default 90).
    compaction_levels: an expansion gathers the node's scenarios into the smallest of
        `compaction_levels` static sizes (K, K/2, K/4, ..., multiples of 8, at least 8)
        that holds them, so that its cost scales with the node's scenario count rather
        than K. 1 turns compaction off; each level compiles one more copy of the
        expansion (compile time grows with the levels, results do not change).
    rollout_compaction_levels: widths the default-policy rollouts step through as they
        end (M, M/2, M/4, ... lanes, M = A x the node's scenarios); None takes
        `compaction_levels`. Long rollout tails (Tag) run cheaper with more levels;
        each level compiles one more copy of the rollout loop (results do not change).
    belief_policy_sets: with a `Model.belief_policy`, the rollouts of an expansion's
        children run `belief_policy_sets` children (particle sets) at a time (a loop over
        chunks of children; results do not depend on it).
    batch_axis: the `jax.vmap` axis name a batch of searches runs under (`search_batch`
        with vectorize=True sets it), or None for one search. With it, the searches of
        the batch advance in lockstep: each loop of the search runs while ANY search of
        the batch needs it (the others idle through masked, no-op iterations) and each
        branch is chosen for the whole batch, so that vmap never turns them into selects
        over the whole tree or into both branches. Results do not change; calling a
        search with a batch_axis outside a vmap of that name is an "unbound axis" error.
    """

    num_scenarios: int = 500
    max_depth: int = 90
    discount: float | None = None
    pruning_constant: float = 0.0
    xi: float = 0.95
    num_nodes: int = 4096
    num_trials: int = 100
    max_policy_sim_len: int = 90
    compaction_levels: int = 4
    belief_policy_sets: int = 16
    rollout_compaction_levels: int | None = None
    batch_axis: str | None = None

    def __post_init__(self) -> None:
        for field in (
            "num_scenarios",
            "max_depth",
            "num_nodes",
            "num_trials",
            "compaction_levels",
            "belief_policy_sets",
        ):
            value = getattr(self, field)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"SearchParams.{field} must be an int >= 1, got {value!r}")
        levels = self.rollout_compaction_levels
        if levels is not None and (not isinstance(levels, int) or levels < 1):
            raise ValueError(
                "SearchParams.rollout_compaction_levels must be None or an int >= 1, "
                f"got {levels!r}"
            )
        if not isinstance(self.max_policy_sim_len, int) or self.max_policy_sim_len < 0:
            raise ValueError(
                "SearchParams.max_policy_sim_len must be an int >= 0, "
                f"got {self.max_policy_sim_len!r}"
            )
        if self.discount is not None and not 0.0 < float(self.discount) <= 1.0:
            raise ValueError(
                f"SearchParams.discount must be in (0, 1] or None, got {self.discount!r}"
            )
        if float(self.pruning_constant) < 0.0:
            raise ValueError(
                f"SearchParams.pruning_constant (lambda) must be >= 0, got {self.pruning_constant}"
            )
        if not 0.0 <= float(self.xi) <= 1.0:
            raise ValueError(f"SearchParams.xi must be in [0, 1], got {self.xi}")
        if self.num_nodes < 2:
            raise ValueError(f"SearchParams.num_nodes must be >= 2, got {self.num_nodes}")
        if self.batch_axis is not None and not (
            isinstance(self.batch_axis, str) and self.batch_axis
        ):
            raise ValueError(
                f"SearchParams.batch_axis must be None or a vmap axis name, got {self.batch_axis!r}"
            )


def search_discount(model: Model, params: SearchParams) -> float:
    """The search's gamma: `params.discount` when set, else the model's."""
    return float(model.discount if params.discount is None else params.discount)


@struct.dataclass
class SearchOutput:
    """What one search returns (unbatched; vmapped searches add a leading batch axis).

    action: int32[] DESPOT's choice: the action with the best lower bound (or the default
        policy's first action when that is better).
    root_lower, root_upper: f32[] bounds on the root value (regularised, per unit weight).
        root_lower <= root_upper, except after regularisation pruned the root: DESPOT's
        ExploitBlockers then sets both to `root_default`, and a later backup may raise
        root_lower above it (C++ DESPOT's Update does the same; the action is chosen by
        the root's action bounds, which stay ordered).
    root_default: f32[] value of the default policy at the root (DESPOT's default move,
        the root's first lower bound); root_upper == root_default marks a pruned root.
    q_lower, q_upper: f32[A] bounds of the root's action nodes (-inf for illegal actions).
    num_trials: int32[] trials run; num_nodes: int32[] belief nodes used (root included).
    num_expansions: int32[] expanded belief nodes; max_depth_reached: int32[] deepest node
        a trial reached; capacity_exhausted: bool[] an expansion did not fit (node capacity
        or the state store) and the search stopped.
    scenario_steps: int32[] scenario-steps simulated (expansions, rollouts, replays).
    """

    action: Array
    root_lower: Array
    root_upper: Array
    root_default: Array
    q_lower: Array
    q_upper: Array
    num_trials: Array
    num_nodes: Array
    num_expansions: Array
    max_depth_reached: Array
    capacity_exhausted: Array
    scenario_steps: Array


def mode_state_policy(
    state_index: Callable[[Params, State], Array],
    num_indices: int,
    state_action: Callable[[Params, State], Array],
) -> BeliefPolicyFn:
    """DESPOT's ModeStatePolicy as a `BeliefPolicyFn`: every entry of a set takes the action
    that `state_action` (a policy of the fully observable problem, e.g. its MDP policy)
    gives the set's most likely state (it ignores `last_obs`: DESPOT also splits a set by
    observation, which a model can add by passing per-observation sets or weights, as
    Tag does).

    state_index: `(params, state) -> int32[]` in `[0, num_indices)`, the discrete state
    (DESPOT's StateIndexer); state_action: `(params, state) -> int32[]`. The mode is chosen
    as DESPOT's ModeStatePolicy::Action does, walking the set's entries in order and keeping
    the entry whose index's running weight first exceeds the largest so far: the index with
    the largest summed weight, among ties the one whose last entry comes first; that last
    entry is the state `state_action` gets.
    """

    def policy(
        params: Params, states: State, weights: Array, sets: Array, last_obs: Array, num_sets: int
    ) -> Array:
        del last_obs
        m = weights.shape[0]
        index = jax.vmap(state_index, in_axes=(None, 0))(params, states)
        idx = jnp.clip(index.astype(jnp.int32), 0, num_indices - 1)
        member = (weights > 0) & (sets >= 0) & (sets < num_sets)
        bins = num_sets * num_indices
        seg = jnp.where(member, sets * num_indices + idx, bins)
        hist = jax.ops.segment_sum(jnp.where(member, weights, 0.0), seg, bins)
        hist = hist.reshape(num_sets, num_indices)
        last = jax.ops.segment_max(jnp.where(member, jnp.arange(m, dtype=jnp.int32), -1), seg, bins)
        last = last.reshape(num_sets, num_indices)
        top = hist == jnp.max(hist, axis=1, keepdims=True)
        key = jnp.where(top & (last >= 0), last, m)
        mode = jnp.clip(jnp.min(key, axis=1), 0, m - 1)  # an empty set: entry 0
        rep = jax.tree_util.tree_map(lambda x: x[mode], states)
        own = jnp.clip(sets, 0, num_sets - 1)
        return jax.vmap(state_action, in_axes=(None, 0))(params, rep).astype(jnp.int32)[own]

    return policy


def ignore_params(fn: Callable[..., Any]) -> Callable[..., Any]:
    """A `Model` function `(params, *args) -> fn(*args)` from a function of a model that has
    no parameters (RockSample, Tag: their tables are constants of the model); `fn` stays
    reachable as its `__wrapped__`."""

    @functools.wraps(fn)
    def without_params(params: Params, *args: Any) -> Any:
        del params
        return fn(*args)

    return without_params


def raw_key(key: PRNGKey) -> Array:
    """`key` as raw key data `uint32[..., 2]`: a typed key (`jax.random.key`) is unwrapped,
    a raw key (`jax.random.PRNGKey`) is returned as is. The solver's entry points call it, so
    that they accept both kinds and batches of keys keep their leading axes."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def scenario_keys(stream_key: PRNGKey, num_scenarios: int, depth: int) -> PRNGKey:
    """Keys of every (scenario, depth): `[K, D]`, entry `[k, d]` = fold_in(fold_in(s, k), d)."""

    def per_scenario(k):
        base = jax.random.fold_in(stream_key, k)
        return jax.vmap(lambda d: jax.random.fold_in(base, d))(jnp.arange(depth))

    return jax.vmap(per_scenario)(jnp.arange(num_scenarios))


def _mix32(x: jax.Array) -> jax.Array:
    """murmur3's 32-bit finaliser: a cheap, well-mixed integer hash (uint32 -> uint32)."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x85EBCA6B)
    x = x ^ (x >> 13)
    x = x * jnp.uint32(0xC2B2AE35)
    return x ^ (x >> 16)


def scenario_randoms(stream_key: PRNGKey, num_scenarios: int, depth: int, num: int) -> Array:
    """Uniforms `f32[K, D, R]` in [0, 1) of every (scenario, depth, component).

    A counter-based hash of (key, k, d, r): deterministic, independent of the tree, cheap.
    """
    data = jnp.asarray(raw_key(stream_key), jnp.uint32).reshape(-1)
    k = jnp.arange(num_scenarios, dtype=jnp.uint32)[:, None, None]
    d = jnp.arange(depth, dtype=jnp.uint32)[None, :, None]
    r = jnp.arange(num, dtype=jnp.uint32)[None, None, :]
    h = _mix32(_mix32(k * jnp.uint32(0x9E3779B1) + data[-1]) + data[0])
    h = _mix32(_mix32(h + d * jnp.uint32(0x85EBCA77)) ^ (r * jnp.uint32(0xC2B2AE3D) + data[-1]))
    h = _mix32(h + jnp.uint32(0x27D4EB2F))
    return ((h >> 8).astype(jnp.float32) * (1.0 / (1 << 24))).astype(jnp.float32)


def model_random(model: Model, key: PRNGKey) -> Array:
    """What `model.step` takes as randomness, drawn from a key (environment / filter use):
    the key itself, or `f32[num_random]` uniforms."""
    if model.num_random is None:
        return key
    return jax.random.uniform(key, (model.num_random,), jnp.float32)


def check_step_output(out: Any, state: State, where: str) -> None:
    """Trace-time check of a model callback's `StepOutput` against the input state.

    Raises ValueError naming the callback and the wrong field (shape or dtype).
    """
    if not isinstance(out, StepOutput):
        raise ValueError(f"{where} must return a StepOutput, got {type(out).__name__}")
    in_struct = jax.tree_util.tree_structure(state)
    out_struct = jax.tree_util.tree_structure(out.state)
    if str(in_struct) != str(out_struct):
        raise ValueError(
            f"{where}: StepOutput.state has pytree structure {out_struct}, expected {in_struct}"
        )
    leaves_in = jax.tree_util.tree_leaves(state)
    for a, b in zip(leaves_in, jax.tree_util.tree_leaves(out.state), strict=True):
        if jnp.shape(a) != jnp.shape(b) or jnp.result_type(a) != jnp.result_type(b):
            raise ValueError(
                f"{where}: StepOutput.state leaf is {jnp.result_type(b)}{list(jnp.shape(b))}, "
                f"expected {jnp.result_type(a)}{list(jnp.shape(a))} (same as the input state)"
            )
    check_scalar(out.reward, jnp.floating, f"{where}: StepOutput.reward")
    check_scalar(out.obs, jnp.integer, f"{where}: StepOutput.obs")
    check_scalar(out.terminal, jnp.bool_, f"{where}: StepOutput.terminal")


def check_scalar(x: Any, kind: Any, where: str) -> None:
    """Raise ValueError unless `x` is a scalar array of the dtype kind (jnp.floating, ...)."""
    shape = jnp.shape(x)
    dtype = jnp.result_type(x)
    if shape != ():
        raise ValueError(f"{where} must be a scalar (shape []), got shape {list(shape)}")
    if not jnp.issubdtype(dtype, kind):
        raise ValueError(f"{where} must have a {kind.__name__} dtype, got {dtype}")


def check_array(x: Any, shape: tuple[int, ...], kind: Any, where: str) -> None:
    """Raise ValueError unless `x` has exactly `shape` and a dtype of kind `kind`."""
    try:
        chex.assert_shape(x, shape)
    except AssertionError as error:
        raise ValueError(f"{where} must have shape {list(shape)}, got {list(jnp.shape(x))}") from (
            error
        )
    if not jnp.issubdtype(jnp.result_type(x), kind):
        raise ValueError(f"{where} must have a {kind.__name__} dtype, got {jnp.result_type(x)}")
