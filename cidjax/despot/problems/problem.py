"""A benchmark problem: a `Model` plus what an episode needs (initial belief, true state)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax

from cidjax.despot.base import Model, State
from cidjax.despot.belief import ParticleBelief


@dataclasses.dataclass(frozen=True)
class Problem:
    """A POMDP benchmark (static, hashable).

    name: CLI name. model: the solver's `Model`. params: the model's parameters (`Params`,
        any pytree; None for a model without any), handed to every model call; not part
        of the problem's hash or equality (the jitted episode functions take it as an
        argument).
    initial_belief: `initial_belief(true_state) -> ParticleBelief` (P particles, jit-able);
        it may read only the observable part of the true start state (Tag: the robot cell).
    sample_state: `sample_state(key) -> State` the hidden true initial state (jit-able).
    max_steps: episode length limit (DESPOT's sim_len, default 90).
    resample_threshold: particle-filter ESS fraction that triggers resampling (0: never,
        for exact enumerated beliefs).
    """

    name: str
    model: Model
    initial_belief: Callable[[State], ParticleBelief]
    sample_state: Callable[[jax.Array], State]
    max_steps: int = 90
    resample_threshold: float = 0.0
    params: Any = dataclasses.field(default=None, hash=False, compare=False)
