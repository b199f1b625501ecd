"""Validation problems, the particle filter and the `pomdp-bench` command."""

from __future__ import annotations

import functools
import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.cli import main
from cidjax.despot import ParticleBelief, belief_update, check_model
from cidjax.despot.problems import get_problem
from cidjax.despot.problems.rocksample import EAST, SAMPLE, rocksample
from cidjax.despot.problems.tag import TAG, floor_cells, tag
from cidjax.despot.problems.tiger import tiger_model


def tiger_optimal_value(belief: float = 0.5, points: int = 10001) -> float:
    """Optimal value of episodic Tiger by value iteration over a fine belief grid."""
    gamma, acc = 0.95, 0.85
    b = np.linspace(0.0, 1.0, points)
    v = np.zeros_like(b)
    for _ in range(5000):
        open_left = -100.0 * b + 10.0 * (1 - b)
        open_right = 10.0 * b - 100.0 * (1 - b)
        p_left = acc * b + (1 - acc) * (1 - b)
        b_left = acc * b / p_left
        b_right = (1 - acc) * b / np.maximum(1 - p_left, 1e-12)
        listen = -1.0 + gamma * (
            p_left * np.interp(b_left, b, v) + (1 - p_left) * np.interp(b_right, b, v)
        )
        new = np.maximum(np.maximum(open_left, open_right), listen)
        if np.max(np.abs(new - v)) < 1e-10:
            break
        v = new
    return float(np.interp(belief, b, v))


def _tiger_bench(tmp_path, episodes: int, scenarios: int, seed: int) -> dict:
    out = tmp_path / "tiger.json"
    argv = ["pomdp-bench", "--problem", "tiger", "--episodes", str(episodes)]
    argv += ["--scenarios", str(scenarios), "--trials", "50", "--batch", "50"]
    argv += ["--seed", str(seed), "--depth", "20", "--nodes", "1024"]
    argv += ["--json", str(out), "--no-progress"]
    assert main(argv) == 0
    return json.loads(out.read_text())


def test_tiger_return_matches_exact_value_iteration(tmp_path):
    optimum = tiger_optimal_value()
    assert optimum == pytest.approx(3.77, abs=0.02)
    res = _tiger_bench(tmp_path, episodes=200, scenarios=100, seed=1)
    for key in (
        "problem",
        "episodes",
        "mean_discounted_return",
        "stderr",
        "time_per_move_s",
        "trials_per_move",
        "scenario_steps_per_s",
    ):
        assert key in res
    assert res["episodes"] == 200 and len(res["returns"]) == 200
    assert abs(res["mean_discounted_return"] - optimum) < 3.0 * res["stderr"]


@pytest.mark.slow
def test_tiger_return_over_1000_episodes(tmp_path):
    res = _tiger_bench(tmp_path, episodes=1000, scenarios=500, seed=2)
    assert abs(res["mean_discounted_return"] - tiger_optimal_value()) < 3.0 * res["stderr"]


def test_lockstep_batches_give_the_same_episodes(tmp_path):
    """`--lockstep` (the batch's searches side by side) plays the same episodes as the
    default one-after-another batch; the timed search runs in lockstep too."""
    results = []
    for extra in ([], ["--lockstep"]):
        out = tmp_path / f"tiger{len(extra)}.json"
        argv = ["pomdp-bench", "--problem", "tiger", "--episodes", "6", "--batch", "3"]
        argv += ["--scenarios", "32", "--trials", "8", "--depth", "12", "--nodes", "256"]
        argv += ["--seed", "4", "--json", str(out), "--no-progress", *extra]
        assert main(argv) == 0
        results.append(json.loads(out.read_text()))
    assert results[1]["lockstep"] and not results[0]["lockstep"]
    np.testing.assert_allclose(results[1]["returns"], results[0]["returns"], atol=1e-5)
    assert results[1]["trials_per_move"] == results[0]["trials_per_move"]
    timed = tmp_path / "timed.json"
    argv = ["pomdp-bench", "--problem", "tiger", "--episodes", "2", "--batch", "2"]
    argv += ["--scenarios", "32", "--time-per-move", "0.02", "--depth", "12", "--nodes", "256"]
    argv += ["--lockstep", "--json", str(timed), "--no-progress"]
    assert main(argv) == 0
    assert json.loads(timed.read_text())["trials_per_move"] >= 1


def test_cli_rejects_bad_arguments(capsys):
    assert main(["pomdp-bench", "--problem", "tiger", "--episodes", "0", "--trials", "3"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["pomdp-bench", "--problem", "tiger", "--trials", "3", "--time-per-move", "1"])


def test_cli_cpus_option_checks():
    from cidjax.commands.pomdp_bench import pin_cpus

    with pytest.raises(ValueError, match="--cpus must be >= 1"):
        pin_cpus(0)
    jnp.zeros(1).block_until_ready()  # the backend exists: pinning now would not apply
    before = os.sched_getaffinity(0)
    with pytest.raises(RuntimeError, match="already exists"):
        pin_cpus(1)
    assert os.sched_getaffinity(0) == before


def test_cli_lists_every_problem():
    # pomdp_bench keeps a literal copy of the names (its --help must not import jax).
    from cidjax.commands.pomdp_bench import PROBLEMS
    from cidjax.despot.problems import PROBLEM_NAMES

    assert PROBLEMS == PROBLEM_NAMES


def test_unknown_problem_is_a_clear_error():
    with pytest.raises(ValueError, match="problem must be one of"):
        get_problem("rocksample-3-3")


def _bench_returns(tmp_path, problem: str) -> list[float]:
    out = tmp_path / "bench.json"
    argv = ["pomdp-bench", "--problem", problem, "--episodes", "6", "--batch", "3"]
    argv += ["--scenarios", "32", "--trials", "8", "--depth", "12", "--nodes", "256"]
    argv += ["--seed", "4", "--json", str(out), "--no-progress"]
    assert main(argv) == 0
    res = json.loads(out.read_text())
    assert res["problem"] == problem
    return res["returns"]


def test_pomdp_bench_runs_a_users_own_problem(tmp_path):
    """`--problem FILE.py:NAME` and `MODULE:NAME` (a Problem or a factory of one) load the
    user's Problem: here Tiger from outside, which must play Tiger's episodes."""
    mine = tmp_path / "my_pomdp.py"
    mine.write_text("from cidjax.despot.problems.tiger import tiger\nPROBLEM = tiger()\n")
    expected = _bench_returns(tmp_path, "tiger")
    assert _bench_returns(tmp_path, f"{mine}:PROBLEM") == expected
    assert _bench_returns(tmp_path, "cidjax.despot.problems.tiger:tiger") == expected


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("tigre", "problem must be one of tiger, .*FILE.py:NAME"),
        ("{tmp}/missing.py:PROBLEM", "no file"),
        ("{tmp}/my_pomdp.py:NOPE", "has no 'NOPE' \\(its Problems: PROBLEM\\)"),
        ("{tmp}/my_pomdp.py:NUMBER", "NUMBER is a int, not a cidjax.despot.problems.Problem"),
        ("no_such_package.mod:PROBLEM", "cannot import no_such_package.mod"),
        (":PROBLEM", "expected FILE.py:NAME or MODULE:NAME"),
    ],
)
def test_bad_problem_specs_are_clear_errors(tmp_path, capsys, spec, message):
    mine = tmp_path / "my_pomdp.py"
    mine.write_text(
        "from cidjax.despot.problems.tiger import tiger\nPROBLEM = tiger()\nNUMBER = 3\n"
    )
    argv = ["pomdp-bench", "--problem", spec.format(tmp=tmp_path), "--trials", "2"]
    assert main([*argv, "--episodes", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "cidjax pomdp-bench: error:" in err

    assert re.search(message, err), err


@pytest.mark.parametrize("name", ["tiger", "rocksample-7-8", "tag", "tag-shr"])
def test_models_pass_the_boundary_checks(name):
    problem = get_problem(name)
    state = problem.sample_state(jax.random.PRNGKey(0))
    random = jnp.zeros((problem.model.num_random,), jnp.float32)
    check_model(problem.model, problem.params, state, random)


def test_rocksample_definition():
    problem = rocksample(7, 8)
    model = problem.model
    rs_step = functools.partial(model.step, None)
    belief = problem.initial_belief(problem.sample_state(jax.random.PRNGKey(0)))
    assert belief.num_particles == 256
    lb = jax.vmap(model.lower_bound, in_axes=(None, 0))(None, belief.states)
    ub = jax.vmap(model.upper_bound, in_axes=(None, 0))(None, belief.states)
    assert np.all(np.asarray(ub) >= np.asarray(lb) - 1e-5)
    # All rocks bad: the MDP value is walking east (the EAST lower bound).
    bad = belief.states[0]
    assert float(model.upper_bound(None, bad)) == pytest.approx(float(model.lower_bound(None, bad)))
    # Exiting east from x = 6 ends the episode with +10.
    k = 8
    at_edge = jnp.int32(((3 * 7 + 6) << k) | 0xFF)
    out = rs_step(at_edge, jnp.int32(EAST), jnp.zeros((1,)))
    assert bool(out.terminal) and float(out.reward) == 10.0
    # Rock 1 sits at (0, 1): sampling it good gives +10 and makes it bad.
    on_rock = jnp.int32(((1 * 7 + 0) << k) | 0b10)
    out = rs_step(on_rock, jnp.int32(SAMPLE), jnp.zeros((1,)))
    assert float(out.reward) == 10.0 and int(out.state) & 0b10 == 0
    out = rs_step(out.state, jnp.int32(SAMPLE), jnp.zeros((1,)))
    assert float(out.reward) == -10.0
    # Checking a rock from its own cell is exact (efficiency 1).
    check = jnp.int32(SAMPLE + 1 + 1)
    for u in (0.0, 0.999):
        out = rs_step(on_rock, check, jnp.full((1,), u))
        assert int(out.obs) == 1


def test_tag_definition():
    assert len(floor_cells()) == 29
    problem = tag()
    model = problem.model
    same = jnp.array([10, 10, -1], jnp.int32)
    out = model.step(None, same, jnp.int32(TAG), jnp.array([0.5, 0.5]))
    assert bool(out.terminal) and float(out.reward) == 10.0
    apart = jnp.array([0, 20, -1], jnp.int32)
    out = model.step(None, apart, jnp.int32(TAG), jnp.array([0.5, 0.5]))
    assert not bool(out.terminal) and float(out.reward) == -10.0
    # Opponent at (1, 4), robot at (5, 0): west 0.4, north is a wall (0.4 stays), stay 0.2.
    us = jax.random.uniform(jax.random.PRNGKey(0), (4000, 2))
    outs = jax.vmap(lambda u: model.step(None, apart, jnp.int32(0), u))(us)
    opp = np.asarray(outs.state[:, 1])
    assert np.mean(opp == 20) == pytest.approx(0.6, abs=0.03)
    assert np.mean(opp == 19) == pytest.approx(0.4, abs=0.03)
    # The shortest-path upper bound is optimistic for a state next to the opponent.
    assert float(model.upper_bound(None, same)) == pytest.approx(10.0)


def test_particle_filter_normalises_and_recovers():
    model = tiger_model()
    belief = ParticleBelief(jnp.array([0, 1], jnp.int32), jnp.array([0.5, 0.5], jnp.float32))
    heard_left = jnp.int32(0)
    new, info = belief_update(
        jax.random.PRNGKey(0), model, None, belief, jnp.int32(2), heard_left, 0.0
    )
    np.testing.assert_allclose(np.asarray(new.weights), [0.85, 0.15], rtol=1e-5)
    assert not bool(info.recovered)
    # An impossible observation (nothing heard after listening) rejects every particle.
    new, info = belief_update(jax.random.key(0), model, None, belief, jnp.int32(2), jnp.int32(2))
    assert bool(info.recovered)
    np.testing.assert_allclose(float(jnp.sum(new.weights)), 1.0, rtol=1e-6)


def test_particle_filter_resamples_when_ess_is_low():
    problem = tag()
    state = jnp.array([0, 28, -1], jnp.int32)
    belief = problem.initial_belief(state)
    # Not seeing the opponent removes the particles in the robot's cell; seeing it in
    # the robot's cell keeps only those: ESS collapses and the filter resamples.
    new, info = belief_update(
        jax.random.PRNGKey(1), problem.model, problem.params, belief, jnp.int32(4), 29
    )
    assert bool(info.resampled) or bool(info.recovered)
    np.testing.assert_allclose(float(jnp.sum(new.weights)), 1.0, rtol=1e-5)
