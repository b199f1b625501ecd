"""Generic IS-DESPOT online POMDP solver in JAX (see docs/despot.md).

A POMDP is a `Model` of pure per-scenario functions, each taking the model's parameters (any
pytree, passed through by the search as `model_params`) first; `search` builds a DESPOT tree
over K scenarios in preallocated arrays inside one jitted computation and returns the action
with statistics; `jax.vmap` runs a batch of independent searches. `search_for_time` spends a
wall-clock budget per move. `ParticleBelief`, `sample_scenarios` and `belief_update` are the
weighted particle filter. Validation problems live in `cidjax.despot.problems`.
"""

from cidjax.despot.base import (
    BeliefPolicyFn,
    DefaultPolicyFn,
    LegalActionsFn,
    Model,
    ObsLikelihoodFn,
    Params,
    ProposalStepFn,
    SearchOutput,
    SearchParams,
    StepFn,
    StepOutput,
    ValueFn,
    ignore_params,
    mode_state_policy,
    raw_key,
    scenario_keys,
)
from cidjax.despot.belief import ParticleBelief, UpdateInfo, sample_scenarios
from cidjax.despot.belief import update as belief_update
from cidjax.despot.expansion import node_scenarios
from cidjax.despot.search import (
    check_model,
    search,
    search_batch,
    search_continue,
    search_for_time,
    search_init,
    search_output,
    search_with_state,
)
from cidjax.despot.search_state import SearchState
from cidjax.despot.tree import Tree

__all__ = [
    "BeliefPolicyFn",
    "DefaultPolicyFn",
    "LegalActionsFn",
    "Model",
    "ObsLikelihoodFn",
    "Params",
    "ParticleBelief",
    "ProposalStepFn",
    "SearchOutput",
    "SearchParams",
    "SearchState",
    "StepFn",
    "StepOutput",
    "Tree",
    "UpdateInfo",
    "ValueFn",
    "belief_update",
    "check_model",
    "ignore_params",
    "mode_state_policy",
    "node_scenarios",
    "raw_key",
    "scenario_keys",
    "sample_scenarios",
    "search",
    "search_batch",
    "search_continue",
    "search_for_time",
    "search_init",
    "search_output",
    "search_with_state",
]
