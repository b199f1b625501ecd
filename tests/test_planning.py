"""The planner interface: registry and input validation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from cidjax.planning import planner as planning


@struct.dataclass
class _Obs:
    """The fields of `cidjax.world.Observation` that validation reads."""

    x: jax.Array
    y: jax.Array
    speed: jax.Array
    valid: jax.Array


def _inputs(v: int = 3) -> planning.PlannerInputs:
    intent = np.tile(np.array([0.8, 0.1, 0.1], np.float32), (v, 1))
    style = np.tile(np.array([0.25, 0.25, 0.25, 0.25], np.float32), (v, 1))
    obs = _Obs(
        x=jnp.arange(v, dtype=jnp.float32) * 10.0,
        y=jnp.full((v,), 1.75),
        speed=jnp.full((v,), 10.0),
        valid=jnp.ones((v,), bool),
    )
    return planning.PlannerInputs(
        obs=obs,
        history_x=jnp.zeros((4, v)),
        history_y=jnp.zeros((4, v)),
        history_valid=jnp.ones((4, v), bool),
        intent_probs=jnp.asarray(intent),
        style_probs=jnp.asarray(style),
    )


def test_valid_inputs_pass_host_and_trace_checks():
    inputs = _inputs()
    planning.validate_inputs(inputs, num_vehicles=3)
    assert planning.check_input_shapes(inputs) == 3
    assert jax.jit(lambda i: jnp.float32(planning.check_input_shapes(i)))(inputs) == 3
    batched = jax.tree.map(lambda a: jnp.stack([a, a]), inputs)
    planning.validate_inputs(batched)


def test_wrong_number_of_vehicles_is_rejected():
    inputs = _inputs(3)
    with pytest.raises(ValueError, match="expects 4"):
        planning.validate_inputs(inputs, num_vehicles=4)
    bad = inputs.replace(style_probs=jnp.full((2, 4), 0.25))
    with pytest.raises(ValueError, match="style_probs"):
        planning.validate_inputs(bad)
    with pytest.raises(ValueError, match="style_probs"):
        planning.check_input_shapes(bad)


def test_probabilities_must_sum_to_one_for_valid_exo_rows():
    inputs = _inputs(3)
    bad = inputs.replace(intent_probs=inputs.intent_probs.at[2].set(jnp.array([0.5, 0.1, 0.1])))
    with pytest.raises(ValueError, match=r"intent_probs.*vehicle \(2,\).*sum to 1"):
        planning.validate_inputs(bad)
    negative = inputs.replace(
        style_probs=inputs.style_probs.at[1].set(jnp.array([1.5, -0.5, 0, 0]))
    )
    with pytest.raises(ValueError, match=">= 0"):
        planning.validate_inputs(negative)
    # Rows of the ego and of absent vehicles are ignored.
    ignored = bad.replace(obs=bad.obs.replace(valid=jnp.array([True, True, False])))
    ignored = ignored.replace(style_probs=ignored.style_probs.at[0].set(0.0))
    planning.validate_inputs(ignored)


@pytest.fixture(autouse=True)
def _private_registry(monkeypatch):
    """Test planners go into a copy of the registry, so they never leak into other tests."""
    monkeypatch.setattr(planning, "_REGISTRY", dict(planning._REGISTRY))


def test_unknown_planner_lists_known_names():
    planning.register_planner("test-dummy", _DummyPlanner)
    with pytest.raises(ValueError, match=r"unknown planner 'nope'.*test-dummy"):
        planning.make_planner("nope")
    assert "test-dummy" in planning.planner_names()


@dataclasses.dataclass(frozen=True)
class _DummyPlanner:
    gain: float = 1.0

    def init(self, road):
        return ()

    def act(self, key, planner_state, inputs):
        return None, planner_state, {"gain": jnp.float32(self.gain)}


def test_registry_builds_with_overrides_and_refuses_name_clash():
    planning.register_planner("test-dummy", _DummyPlanner)
    planner = planning.make_planner("test-dummy", gain=2.0)
    assert planner.gain == 2.0
    assert isinstance(planner, planning.Planner)
    with pytest.raises(ValueError, match="already registered"):
        planning.register_planner("test-dummy", lambda **kw: _DummyPlanner(**kw))
    with pytest.raises(ValueError, match="lower-case"):
        planning.register_planner("Bad Name", _DummyPlanner)
