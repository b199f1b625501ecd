"""examples/custom_pomdp.py, a user's own POMDP on the solver: its physics, its bounds,
and that closed-loop DESPOT beats the fixed policies on the same episode distribution."""

import importlib.util
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.despot import check_model

PATH = Path(__file__).resolve().parents[2] / "examples" / "custom_pomdp.py"


@pytest.fixture(scope="module")
def crossing():
    spec = importlib.util.spec_from_file_location("custom_pomdp", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _state(ego, other, intent, prev):
    return jnp.array([ego, other, intent, prev], jnp.int32)


def test_yielding_driver_holds_until_the_ego_clears(crossing):
    move = jnp.zeros((1,), jnp.float32)  # random < P_MOVE: the other would move
    held = crossing.step(crossing.PARAMS, _state(3, crossing.STOP_CELL, crossing.YIELD, 3), 0, move)
    assert int(held.state[1]) == crossing.STOP_CELL and not bool(held.terminal)
    goes = crossing.step(crossing.PARAMS, _state(3, crossing.STOP_CELL, crossing.GOES, 3), 0, move)
    assert int(goes.state[1]) == crossing.STOP_CELL + 1
    cleared_state = _state(crossing.CLEAR_CELL, 4, crossing.YIELD, 4)
    cleared = crossing.step(crossing.PARAMS, cleared_state, 0, move)
    assert int(cleared.state[1]) == 5


def test_crash_and_arrival_end_the_episode(crossing):
    move = jnp.zeros((1,), jnp.float32)
    crash = crossing.step(crossing.PARAMS, _state(4, 4, crossing.GOES, 3), crossing.CREEP, move)
    assert bool(crash.terminal) and float(crash.reward) == -101.0
    arrive = crossing.step(crossing.PARAMS, _state(8, 9, crossing.GOES, 8), crossing.GO, move)
    assert bool(arrive.terminal) and float(arrive.reward) == 9.0


def test_upper_bound_is_the_full_speed_return(crossing):
    g = crossing.DISCOUNT
    # From cell 6: two steps (6 -> 8 -> 10): -1 - g + 10 g.
    got = float(crossing.upper_bound(crossing.PARAMS, _state(6, 0, 0, 0)))
    assert got == pytest.approx(-1 - g + 10 * g, rel=1e-5)
    assert float(crossing.upper_bound(crossing.PARAMS, _state(crossing.GOAL, 0, 0, 0))) == 0.0


def test_despot_beats_the_fixed_policies(crossing):
    check_model(crossing.MODEL, crossing.PARAMS, _state(0, 2, 0, 2), jnp.zeros((1,), jnp.float32))
    rows = crossing.compare(episodes=20, seed=0, scenarios=64, trials=20)
    despot = rows.pop("despot")[0]
    assert despot > max(mean for mean, _ in rows.values())
    assert despot <= float(crossing.upper_bound(crossing.PARAMS, _state(0, 0, 0, 0)))
    assert np.isfinite([se for _, se in rows.values()]).all()
