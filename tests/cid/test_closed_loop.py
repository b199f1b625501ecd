"""Every search planner (cid, cid-despot, pessimistic, optimistic) drives the closed loop
(world, classifiers, belief filter, search) at a small K, in one compiled program."""

from __future__ import annotations

import dataclasses

import numpy as np

from cidjax.evaluation.runner import OUTCOME_NAMES, EvalSettings, run_episodes
from cidjax.inference.online import load_default_classifiers
from cidjax.world.config import default_world_config

FAMILY = ("cid", "cid-despot", "pessimistic", "optimistic")
SMALL = dict(num_scenarios=8, depth=8, num_trials=2, max_nodes=128, rollout_steps=3)
WORLD = dataclasses.replace(default_world_config(), time_limit_s=5.0)


def test_every_search_planner_drives_a_short_episode_in_one_program():
    settings = EvalSettings(
        suite="scenario-1",
        planners=FAMILY,
        episodes=1,
        seed=0,
        batch_size=1,
        chunk_steps=WORLD.max_steps,
        planner_overrides=tuple((p, tuple(sorted(SMALL.items()))) for p in FAMILY),
        gifs=False,
    )
    classifiers = load_default_classifiers()
    compiles, runs = {}, {}
    for name in (*FAMILY, "cid"):
        results, traces, timing = run_episodes(
            name, settings, [0], WORLD, classifiers, keep_trace=lambda r: True
        )
        compiles.setdefault(name, []).append(timing["compile_s"])
        (result,), (trace,) = results, traces
        record = trace.record
        alive_steps = result.decisions
        assert result.outcome in OUTCOME_NAMES.values()
        assert len(record.time_s) == alive_steps + 1 and alive_steps > 0, name  # trimmed
        for field in ("x", "y", "speed", "heading"):
            assert np.isfinite(getattr(record, field)).all(), (name, field)
        ego_speed = record.speed[: alive_steps + 1, 0]
        # the ego's speed control settles on the limit with an overshoot under 1 %
        assert (ego_speed >= 0).all() and (ego_speed <= 1.01 * float(record.road.speed_limit)).all()
        beliefs = record.info["style_probs"][: alive_steps + 1]  # [T, V, 4] filtered
        np.testing.assert_allclose(beliefs.sum(-1), 1.0, atol=1e-4)
        if name in runs:  # the second cid run: the same episode again
            same = dict(decision_latency_ms=runs[name].decision_latency_ms)
            assert dataclasses.replace(result, **same) == runs[name]
        runs[name] = result
    # The first planner compiled the loop; the other three (and the rerun) reused it.
    assert compiles["cid"][0] > 0
    assert [compiles[p] for p in FAMILY[1:]] == [[0.0], [0.0], [0.0]]
    assert compiles["cid"][1] == 0.0
