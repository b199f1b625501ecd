"""The planning layer: the `Planner` interface and registry, and the `Agent` (online
inference plus a planner) that any world drives the ego with.

- `cidjax.planning.planner`: `Planner`, `PlannerInputs`, `make_planner`, the registry;
- `cidjax.planning.agent`: `Agent`, `AgentState`, `make_agent`.
"""

from cidjax.planning.agent import Agent, AgentState, make_agent
from cidjax.planning.planner import (
    PLANNER_CONFIG_DIR,
    PROB_TOLERANCE,
    Planner,
    PlannerFactory,
    PlannerInputs,
    PlannerState,
    check_input_shapes,
    lockstep_planner,
    make_planner,
    planner_names,
    read_planner_config,
    register_planner,
    validate_inputs,
)

__all__ = [
    "PLANNER_CONFIG_DIR",
    "PROB_TOLERANCE",
    "Agent",
    "AgentState",
    "Planner",
    "PlannerFactory",
    "PlannerInputs",
    "PlannerState",
    "check_input_shapes",
    "lockstep_planner",
    "make_agent",
    "make_planner",
    "planner_names",
    "read_planner_config",
    "register_planner",
    "validate_inputs",
]
