"""The planner interface every ego policy implements, and the registry of planners by name.

A planner is a frozen (hashable) dataclass of static settings with two pure functions:

- ``init(road) -> PlannerState``: per-episode state (a pytree; may be empty ``()``),
- ``act(key, planner_state, inputs) -> (EgoCommand, PlannerState, info)``: one decision
  every 0.25 s; unbatched, jit- and vmap-compatible; ``info`` is a dict of arrays whose
  keys are fixed per planner (so that batches of episodes stack them).

An `Agent` (`cidjax.planning.agent`) drives any planner through this interface, in any
world; ``make_planner(name, **overrides)``
builds a registered one. CID variants live in `cidjax.cid`, rule-based ones in
`cidjax.baselines`; both register themselves when imported, and `make_planner` imports
them on first use.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

from cidjax.types import HISTORY_STEPS, NUM_INTENTS, NUM_STYLES

if TYPE_CHECKING:
    from cidjax.interface import EgoCommand, Observation
    from cidjax.road import Road

PlannerState = Any
"""Per-episode planner state: any pytree of arrays (``()`` for stateless planners)."""

PROB_TOLERANCE = 1e-3
"""How far a belief row may sum away from 1 before `validate_inputs` rejects it."""


@struct.dataclass
class PlannerInputs:
    """What a planner sees at one decision (unbatched; V = max vehicles, row 0 = ego).

    Attributes:
      obs: the noise-free observation of the world (`cidjax.interface.Observation`).
      history_x: f32[4, V] m, longitudinal positions of the last 4 steps (0.25 s apart),
        oldest first, last row = now.
      history_y: f32[4, V] m, lateral positions, same layout.
      history_valid: bool[4, V], whether each history entry was observed.
      intent_probs: f32[V, 3], P(LANE_KEEP, LEFT, RIGHT) per vehicle (`cidjax.types.Intent`);
        row 0 (the ego) and invalid rows are ignored.
      style_probs: f32[V, 4], P(NORMAL, LON, LAT, BOTH erratic) per vehicle
        (`cidjax.types.Style`), Bayes-filtered; row 0 and invalid rows are ignored.
    """

    obs: Observation
    history_x: jax.Array
    history_y: jax.Array
    history_valid: jax.Array
    intent_probs: jax.Array
    style_probs: jax.Array

    @property
    def num_vehicles(self) -> int:
        """V, the fixed maximum number of vehicles (ego included)."""
        return int(self.obs.x.shape[-1])


@runtime_checkable
class Planner(Protocol):
    """An ego policy: static settings plus `init` and `act` (see the module docstring)."""

    def init(self, road: Road) -> PlannerState:
        """Per-episode planner state for `road` (a pytree)."""
        ...

    def act(
        self, key: jax.Array, planner_state: PlannerState, inputs: PlannerInputs
    ) -> tuple[EgoCommand, PlannerState, dict[str, jax.Array]]:
        """One decision: the ego command, the new planner state and an info dict of arrays."""
        ...


PLANNER_CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs" / "planners"
"""Where the shipped planner configs live (`configs/planners/`, shipped with the package)."""


def read_planner_config(name_or_path: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """The settings mapping of a planner config: a name in `configs/planners/` or a YAML path.

    Raises:
      FileNotFoundError: no such config (the message lists the shipped ones).
      ValueError: the file does not hold a mapping.
    """
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml"):
        path = PLANNER_CONFIG_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in PLANNER_CONFIG_DIR.glob("*.yaml"))
        raise FileNotFoundError(f"planner config {str(path)!r} not found; shipped: {known}")
    with path.open() as handle:
        values = yaml.safe_load(handle) or {}
    if not isinstance(values, dict):
        raise ValueError(f"{path}: expected a mapping of settings, got {type(values).__name__}")
    return path, values


PlannerFactory = Callable[..., Planner]
"""Builds a planner from keyword overrides of its default settings."""

_REGISTRY: dict[str, PlannerFactory] = {}

_BUILTIN_MODULES = ("cidjax.cid", "cidjax.baselines")
"""Modules whose import registers the planners shipped with cidjax."""

_builtins_loaded = False


def register_planner(name: str, factory: PlannerFactory) -> None:
    """Register `factory` under `name` (lower-case, e.g. ``"cid"``).

    Registering the same factory twice under one name is a no-op (module re-import);
    a different factory under a taken name is an error.
    """
    if not isinstance(name, str) or not name or name != name.strip().lower():
        raise ValueError(f"planner name must be a non-empty lower-case string, got {name!r}")
    if not callable(factory):
        raise ValueError(f"planner factory for {name!r} must be callable, got {factory!r}")
    existing = _REGISTRY.get(name)
    if existing is not None and _qualified_name(existing) != _qualified_name(factory):
        raise ValueError(f"planner name {name!r} is already registered to {existing!r}")
    _REGISTRY[name] = factory


def _qualified_name(obj: Any) -> str:
    return f"{getattr(obj, '__module__', '?')}.{getattr(obj, '__qualname__', repr(obj))}"


def _load_builtins() -> None:
    """Import the modules that register cidjax's own planners (once)."""
    global _builtins_loaded
    if _builtins_loaded:
        return
    for module in _BUILTIN_MODULES:
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as error:
            if error.name is None or not module.startswith(error.name):
                raise
    _builtins_loaded = True


def planner_names() -> list[str]:
    """Sorted names of every registered planner (built-ins included)."""
    _load_builtins()
    return sorted(_REGISTRY)


def make_planner(name: str, **overrides: Any) -> Planner:
    """Build the planner registered as `name`, with keyword `overrides` of its settings.

    Raises:
      ValueError: `name` is not registered (the message lists the known names), or an
        override is not a setting of that planner / has a bad value.
    """
    _load_builtins()
    if name not in _REGISTRY:
        raise ValueError(
            f"unknown planner {name!r}; known planners: {', '.join(planner_names())} "
            "(a planner of your own: `register_planner` it first, or pass its module as "
            "--plugin)"
        )
    return _REGISTRY[name](**overrides)


def lockstep_planner(planner: Planner, axis_name: str) -> Planner:
    """`planner` set up to run under `jax.vmap(..., axis_name=axis_name)`: a planner with
    a `batch_axis` field (the search planners) gets it and searches in lockstep (same
    decisions); any other is returned as is."""
    if "batch_axis" in getattr(planner, "__dataclass_fields__", {}):
        return dataclasses.replace(cast(Any, planner), batch_axis=axis_name)
    return planner


def _fail(field: str, message: str) -> None:
    raise ValueError(f"PlannerInputs.{field}: {message}")


def check_input_shapes(inputs: PlannerInputs) -> int:
    """Trace-time shape check of unbatched `inputs`; returns V. Safe inside jit (static shapes).

    Raises:
      ValueError: a field has the wrong rank or size (the message names the field).
    """
    v = int(jnp.shape(inputs.obs.x)[-1])
    if jnp.ndim(inputs.obs.x) != 1:
        _fail("obs.x", f"must be unbatched f32[V], got shape {jnp.shape(inputs.obs.x)}")
    expected = {
        "history_x": (HISTORY_STEPS, v),
        "history_y": (HISTORY_STEPS, v),
        "history_valid": (HISTORY_STEPS, v),
        "intent_probs": (v, NUM_INTENTS),
        "style_probs": (v, NUM_STYLES),
    }
    for field, shape in expected.items():
        got = tuple(jnp.shape(getattr(inputs, field)))
        if got != shape:
            _fail(field, f"expected shape {shape} for V={v} vehicles, got {got}")
    for field in ("y", "speed", "valid"):
        got = tuple(jnp.shape(getattr(inputs.obs, field)))
        if got != (v,):
            _fail(f"obs.{field}", f"expected shape ({v},) like obs.x, got {got}")
    return v


def validate_inputs(inputs: PlannerInputs, num_vehicles: int | None = None) -> None:
    """Host-side check of concrete `inputs` (unbatched or with leading batch dims), before jit.

    Checks shapes against V (and against `num_vehicles` when given), that beliefs are
    finite, non-negative and that the rows of valid exo-vehicles sum to 1 (within
    `PROB_TOLERANCE`).

    Raises:
      ValueError: naming the field, the offending vehicle and the allowed values.
    """
    x = np.asarray(inputs.obs.x)
    v = x.shape[-1]
    batch = x.shape[:-1]
    if num_vehicles is not None and v != num_vehicles:
        _fail("obs.x", f"has V={v} vehicles, the planner expects {num_vehicles}")
    expected = {
        "history_x": (*batch, HISTORY_STEPS, v),
        "history_y": (*batch, HISTORY_STEPS, v),
        "history_valid": (*batch, HISTORY_STEPS, v),
        "intent_probs": (*batch, v, NUM_INTENTS),
        "style_probs": (*batch, v, NUM_STYLES),
    }
    for field, shape in expected.items():
        got = np.shape(getattr(inputs, field))
        if got != shape:
            _fail(field, f"expected shape {shape} (V={v} vehicles, batch {batch}), got {got}")
    valid = np.asarray(inputs.obs.valid, dtype=bool).copy()
    valid[..., 0] = False  # the ego's belief row is ignored
    for field in ("intent_probs", "style_probs"):
        probs = np.asarray(getattr(inputs, field), dtype=np.float64)
        rows = probs[valid]
        if not np.all(np.isfinite(rows)) or np.any(rows < 0):
            _fail(field, "probabilities of valid exo-vehicles must be finite and >= 0")
        sums = rows.sum(axis=-1)
        bad = np.abs(sums - 1.0) > PROB_TOLERANCE
        if np.any(bad):
            index = np.argwhere(valid)[np.argmax(bad)]
            _fail(
                field,
                f"row of vehicle {tuple(int(i) for i in index)} sums to "
                f"{sums[np.argmax(bad)]:.6f}; each valid exo-vehicle's probabilities must "
                f"sum to 1 (tolerance {PROB_TOLERANCE})",
            )


__all__ = [
    "PLANNER_CONFIG_DIR",
    "PROB_TOLERANCE",
    "Planner",
    "PlannerFactory",
    "PlannerInputs",
    "PlannerState",
    "check_input_shapes",
    "lockstep_planner",
    "make_planner",
    "planner_names",
    "read_planner_config",
    "register_planner",
    "validate_inputs",
]
