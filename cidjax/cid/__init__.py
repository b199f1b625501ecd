"""The CID POMDP model (paper IV-B) and the planners built on it (CID, CID without IS,
pessimistic, optimistic, max-likelihood). Importing it registers those planners with
`cidjax.planning`."""

from cidjax.cid.config import (
    FLAT_SETTINGS,
    CIDConfig,
    EgoSpeedConfig,
    PredictorConfig,
    ProposalConfig,
    RewardConfig,
    config_from_dict,
    load_config,
    with_settings,
)
from cidjax.cid.model import CIDParams, CIDState, ModelStep, StyleParams
from cidjax.cid.planners import (
    BELIEF_MODES,
    CIDPlanner,
    MaxLikelihoodPlanner,
    despot_model,
    keep_lane_unless_better,
    planner_beliefs,
)

__all__ = [
    "BELIEF_MODES",
    "FLAT_SETTINGS",
    "CIDConfig",
    "CIDParams",
    "CIDPlanner",
    "CIDState",
    "EgoSpeedConfig",
    "MaxLikelihoodPlanner",
    "PredictorConfig",
    "ProposalConfig",
    "RewardConfig",
    "ModelStep",
    "StyleParams",
    "config_from_dict",
    "despot_model",
    "keep_lane_unless_better",
    "load_config",
    "planner_beliefs",
    "with_settings",
]
