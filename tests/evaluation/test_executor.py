"""The executors (serial, local processes, Ray) give the same episode records, resume each
other's runs, and schedule tasks so that compiles are shared."""

from __future__ import annotations

import collections
import dataclasses
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

from cidjax.errors import UserError
from cidjax.evaluation.executor import (
    ExecutorSpec,
    Task,
    _choose_task,
    _Program,
    make_tasks,
)
from cidjax.evaluation.runner import EvalSettings, evaluate
from cidjax.evaluation.store import episode_result, read_episode_records
from cidjax.world.config import default_world_config

WORLD = dataclasses.replace(default_world_config(), time_limit_s=8.0)
PLANNERS = ("reactive", "simmobility")


def _settings(out: Path, episodes: int) -> EvalSettings:
    return EvalSettings(
        suite="adversarial",
        planners=PLANNERS,
        episodes=episodes,
        seed=3,
        out_dir=str(out),
        batch_size=1,
        chunk_steps=8,
        gifs=False,
    )


def _records(out: Path) -> dict:
    return {k: episode_result(r) for k, r in read_episode_records(out / "episodes.jsonl").items()}


def _table(out: Path) -> dict:
    summary = json.loads((out / "summary.json").read_text())
    for stats in summary["planners"].values():
        stats.pop("decision_latency_ms")
        stats.pop("compile_s")
        stats.pop("run_s")
    return summary["planners"]


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("serial")
    evaluate(_settings(out, 3), world_config=WORLD, show_progress=False)
    return out


def test_two_local_workers_resume_a_serial_run_with_the_same_records(serial_run, tmp_path):
    evaluate(_settings(tmp_path, 1), world_config=WORLD, show_progress=False)  # episode 0
    evaluate(
        _settings(tmp_path, 3),
        world_config=WORLD,
        show_progress=False,
        executor=ExecutorSpec("local", workers=2),
    )
    assert len(_records(tmp_path)) == 2 * 3
    assert _records(tmp_path) == _records(serial_run)
    assert _table(tmp_path) == _table(serial_run)


@pytest.mark.slow
@pytest.mark.filterwarnings(
    r"ignore:os\.fork\(\) was called:RuntimeWarning"
)  # Ray starts processes
def test_a_two_worker_ray_run_gives_the_serial_records(serial_run, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False)
    try:
        evaluate(
            _settings(tmp_path, 3),
            world_config=WORLD,
            show_progress=False,
            executor=ExecutorSpec("ray", workers=2),
        )
    finally:
        ray.shutdown()
    assert _records(tmp_path) == _records(serial_run)


def test_a_failing_worker_names_the_cause(tmp_path):
    with pytest.raises(RuntimeError, match=r"(?s)worker 0 failed .*no file .*missing_plugin\.py"):
        evaluate(
            _settings(tmp_path, 1),
            world_config=WORLD,
            show_progress=False,
            executor=ExecutorSpec(
                "local", workers=1, plugins=(str(tmp_path / "missing_plugin.py"),)
            ),
        )


def test_classifiers_pickle_to_the_same_predictions():
    from cidjax.inference.online import load_default_classifiers

    classifiers = load_default_classifiers()
    copy = pickle.loads(pickle.dumps(classifiers))
    windows = np.random.default_rng(0).normal(size=(3, 4, 5)).astype(np.float32)
    np.testing.assert_array_equal(copy.intent.probs(windows), classifiers.intent.probs(windows))
    np.testing.assert_array_equal(
        copy.style.probs(windows[..., :3]), classifiers.style.probs(windows[..., :3])
    )
    assert float(copy.style.forgetting) == float(classifiers.style.forgetting)


def test_tasks_are_batches_of_each_planners_pending_episodes():
    tasks = make_tasks(["a", "b"], {"a": [0, 1, 2], "b": [4]}, batch=2)
    assert tasks == [Task("a", (0, 1)), Task("a", (2,)), Task("b", (4,))]


def _programs(**tasks_left: int) -> dict[str, _Program]:
    return {
        name: _Program(collections.deque(Task(name, (i,)) for i in range(n)))
        for name, n in tasks_left.items()
    }


def test_an_idle_worker_keeps_to_its_program_then_takes_a_fresh_one():
    programs = _programs(cid=3, reactive=1, simmobility=2)
    programs["cid"].holders = {0}
    assert _choose_task(0, programs)[0] == "cid"
    # worker 1 holds nothing: the unstarted program with the most tasks left
    assert _choose_task(1, programs)[0] == "simmobility"


def test_a_worker_compiles_a_held_program_only_when_that_saves_time():
    programs = _programs(cid=4)
    programs["cid"].holders = {0}
    assert _choose_task(1, programs) is None  # no timing yet: wait
    programs["cid"].compile_s, programs["cid"].task_s = 100.0, 10.0
    assert _choose_task(1, programs) is None  # 4 x 10 s left < 100 s compile + 10 s
    programs["cid"].compile_s = 20.0
    key, task = _choose_task(1, programs)
    assert key == "cid" and task == Task("cid", (3,))  # from the end: the holder goes on


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"kind": "threads"}, r"executor must be one of serial, local, ray, got 'threads'"),
        ({"kind": "local", "workers": -1}, r"workers must be a non-negative integer, got -1"),
        ({"kind": "local", "address": "auto"}, r"an address is a setting of the ray executor"),
    ],
)
def test_bad_executor_settings(kwargs, message):
    with pytest.raises(UserError, match=message):
        ExecutorSpec(**kwargs)
