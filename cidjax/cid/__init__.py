"""The CID POMDP model (paper IV-B) and the planners built on it (CID, CID without IS,
pessimistic, optimistic, max-likelihood). Importing it registers those planners with
`cidjax.planning`."""

from cidjax.cid.config import CIDConfig, config_from_dict, load_config
from cidjax.cid.model import CIDParams, CIDState, StepOutput
from cidjax.cid.planners import (
    BELIEF_MODES,
    CIDPlanner,
    MaxLikelihoodPlanner,
    despot_model,
    keep_lane_unless_better,
    planner_beliefs,
    search_params,
)

__all__ = [
    "BELIEF_MODES",
    "CIDConfig",
    "CIDParams",
    "CIDPlanner",
    "CIDState",
    "MaxLikelihoodPlanner",
    "StepOutput",
    "config_from_dict",
    "despot_model",
    "keep_lane_unless_better",
    "load_config",
    "planner_beliefs",
    "search_params",
]
