"""The soak of `benchmarks/soak.py` in miniature (issue 25): world episodes of every suite
(default run) and CID decisions on random valid inputs with a small search (8 scenarios,
depth 5; a tree of 32 nodes, and one of 8 that runs out of nodes; slow: the searches'
compiles take minutes here), every check of the full run (docs/reliability.md has its
figures)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

SOAK_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "soak.py"
SMALL_CID = (("num_scenarios", 8), ("num_trials", 2), ("depth", 5), ("max_nodes", 32))


@pytest.fixture(scope="module")
def soak():
    spec = importlib.util.spec_from_file_location("cidjax_soak", SOAK_PATH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_short_world_soak_passes_every_check(soak):
    """Every suite, full checks, 40-step episodes (the world program only)."""
    sizes = soak.Sizes(world_episodes=len(soak.SUITES), world_batch=1, world_chunk=1)
    monitor = soak.Monitor()
    figures = soak.world_soak(0, sizes, monitor, lambda _: None, soak.SUITES, num_steps=40)
    assert monitor.failures == [], monitor.failures
    assert figures["episodes"] == len(soak.SUITES)
    assert sorted(figures["outcomes"]) == sorted(soak.SUITES)


@pytest.mark.slow  # two small CID searches to compile: minutes on 2 busy cores
def test_short_soak_passes_every_check(soak):
    sizes = soak.Sizes(
        world_episodes=len(soak.SUITES),
        world_batch=1,
        world_chunk=1,
        cid_decisions=8,
        cid_batch=4,
        capacity_decisions=8,
        capacity_nodes=8,
    )
    figures, monitor = soak.soak(0, sizes, lambda _: None, overrides=SMALL_CID, num_steps=40)
    assert monitor.failures == [], monitor.failures
    assert figures["world"]["episodes"] == len(soak.SUITES)
    assert sorted(figures["world"]["outcomes"]) == sorted(soak.SUITES)
    assert figures["cid"]["decisions"] == 8
    assert figures["capacity"]["decisions"] == 8
    assert figures["capacity"]["capacity_exhausted"] >= 1
    assert figures["rss_mb"]["baseline"] > 0


def test_random_inputs_are_valid(soak):
    from cidjax.planning import validate_inputs

    roads = soak.make_roads(np.random.default_rng(0), 3)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    batch = jax.jit(jax.vmap(soak.random_inputs))(keys, roads)
    for i in range(3):
        validate_inputs(jax.tree.map(lambda a, i=i: a[i], batch))


def test_the_checks_catch_garbage(soak):
    """An illegal action and a NaN bound of an expanded root are reported."""
    from cidjax.interface import EgoCommand

    monitor = soak.Monitor()
    command = EgoCommand.lane(np.array([1, 0]))
    info = {
        "action": np.array([1, 0]),
        "q_lower": np.array([[0.0, 1.0, 0.0], [0.0, np.nan, 0.0]]),
        "q_upper": np.ones((2, 3)),
        "root_lower": np.zeros(2),
        "root_upper": np.ones(2),
        "root_default": np.zeros(2),
        "target_speed": np.ones(2),
        "weight_sum": np.ones(2),
        "capacity_exhausted": np.array([True, False]),
    }
    legal = np.array([[True, False, True], [True, True, True]])
    info["num_expansions"] = np.array([3, 3])
    counts = soak.check_decisions((command, info, legal), monitor, "t", 2.0)
    assert any("illegal" in f for f in monitor.failures)
    assert any("non-finite q_lower" in f for f in monitor.failures)
    assert counts["capacity_exhausted"] == 1 and counts["root_expanded"] == 2


def test_lower_above_upper_fails_only_for_a_root_not_pruned(soak):
    """Regularisation may leave a pruned root (upper == default value) with its lower bound
    above the upper; any other root with lower > upper is a failure."""
    from cidjax.interface import EgoCommand

    def check(root_default):
        monitor = soak.Monitor()
        info = {
            "action": np.array([0, 0]),
            "q_lower": np.zeros((2, 3)),
            "q_upper": np.ones((2, 3)),
            "root_lower": np.array([2.0, 0.0]),
            "root_upper": np.array([1.0, 1.0]),
            "root_default": np.asarray(root_default),
            "target_speed": np.ones(2),
            "weight_sum": np.ones(2),
            "capacity_exhausted": np.array([False, False]),
            "num_expansions": np.array([3, 3]),
        }
        legal = np.ones((2, 3), bool)
        counts = soak.check_decisions(
            (EgoCommand.lane(np.array([0, 0])), info, legal), monitor, "t", 2.0
        )
        return monitor.failures, counts

    failures, counts = check([0.0, 0.0])
    assert any("lower bound above the upper bound" in f for f in failures)
    assert counts["root_upper_at_default"] == 0
    failures, counts = check([1.0, 0.0])
    assert failures == []
    assert counts["root_upper_at_default"] == 1 and counts["lower_above_upper_at_default"] == 1
