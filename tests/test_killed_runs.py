"""Killed runs (issue 25): `cidjax evaluate` and `cidjax train` killed with SIGKILL at three
points each, then rerun with the same command, give the results of an uninterrupted run,
and no output file is ever half-written. Also: a corrupted episode log or checkpoint is a
clear `UserError` (or the documented recovery of a cut last line).

The commands run as subprocesses sharing one compilation cache (a folder of this module),
so that only the first of each compiles; even so each costs the JAX import and the
program load (about 15 s of CPU for evaluate), so the two kill tests (ten subprocesses)
are marked slow; their last run is recorded in docs/reliability.md. The corrupted-file
tests run in the default test run.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from cidjax.errors import UserError

EVAL_EPISODES = 6
TRAIN_EPOCHS = 6
KILLS = 3
TINY_TRAIN = {
    "task": "style",
    "seed": 0,
    "epochs": TRAIN_EPOCHS,
    "batch_size": 32,
    "keep_checkpoints": 2,
    "model": {"hidden": 8, "num_layers": 1, "head": 8},
    "dataset": {
        "generator": "synthetic",
        "num_episodes": 24,
        "episode_steps": 24,
        "num_vehicles": 4,
    },
}


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """The subprocesses' environment: CPU, one shared compilation cache folder."""
    cache = tmp_path_factory.mktemp("xla")
    return {**os.environ, "JAX_PLATFORMS": "cpu", "CIDJAX_COMPILE_CACHE": str(cache)}


def _cidjax(*args: str) -> list[str]:
    return [sys.executable, "-m", "cidjax.cli", *args]


def run_until(
    cmd: list[str], env: dict, done: Callable[[], bool], log: Path, timeout: float = 300
) -> bool:
    """Run `cmd`; SIGKILL it as soon as `done()` holds (polled every 5 ms). True if it was
    killed so, False if it exited first (with status 0, else the test fails)."""
    with log.open("ab") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if done():
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                return True
            if proc.poll() is not None:
                assert proc.returncode == 0, log.read_text()[-3000:]
                return False
            time.sleep(0.005)
        raise AssertionError(f"{cmd} still running after {timeout} s")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def run_to_end(cmd: list[str], env: dict, log: Path) -> None:
    with log.open("ab") as out:
        subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, check=True, timeout=600)


# ------------------------------------------------------------------------- evaluate


def _eval_cmd(out: Path, world: Path) -> list[str]:
    return _cidjax(
        "evaluate",
        "--planners", "reactive",
        "--suite", "adversarial",
        "--episodes", str(EVAL_EPISODES),
        "--batch-size", "1",
        "--seed", "3",
        "--world", str(world),
        "--out", str(out),
        "--no-gifs",
    )  # fmt: skip


def _episode_lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True) if path.exists() else []


def check_eval_files(out: Path) -> int:
    """Every output file of an evaluation folder is whole; the number of episode lines."""
    lines = _episode_lines(out / "episodes.jsonl")
    for i, line in enumerate(lines):
        if i == len(lines) - 1 and not line.endswith("\n"):
            continue  # a line cut by the kill: the store drops it and reruns the episode
        json.loads(line)
    for name in ("run.json", "summary.json"):
        if (out / name).exists():
            json.loads((out / name).read_text())
    if (out / "world.yaml").exists():
        yaml.safe_load((out / "world.yaml").read_text())
    return len(lines)


def _results(out: Path) -> tuple[dict, list[dict]]:
    """summary.json's planners without the measurements, and the episode records."""
    from cidjax.evaluation.store import episode_result

    summary = json.loads((out / "summary.json").read_text())
    for stats in summary["planners"].values():
        stats.pop("decision_latency_ms")
        stats.pop("compile_s")
        stats.pop("run_s", None)
    for per_planner in summary["per_scenario"].values():
        for stats in per_planner.values():
            stats.pop("decision_latency_ms", None)
    records = [episode_result(json.loads(line)) for line in _episode_lines(out / "episodes.jsonl")]
    return summary, sorted(records, key=lambda r: (r["planner"], r["episode"]))


@pytest.fixture(scope="module")
def eval_runs(tmp_path_factory, env):
    """(uninterrupted folder, killed-and-resumed folder, episode lines at each kill)."""
    import dataclasses

    from cidjax.world.config import default_world_config, save_world_config

    root = tmp_path_factory.mktemp("evaluate")
    world = root / "world.yaml"
    save_world_config(dataclasses.replace(default_world_config(), time_limit_s=8.0), world)
    full, killed = root / "full", root / "killed"
    log = root / "log.txt"
    run_to_end(_eval_cmd(full, world), env, log)
    at_kill = []
    for k in range(1, KILLS + 1):
        path = killed / "episodes.jsonl"
        was_killed = run_until(
            _eval_cmd(killed, world), env, lambda k=k, p=path: len(_episode_lines(p)) >= k, log
        )
        assert was_killed, f"the run ended before kill point {k}"
        at_kill.append(check_eval_files(killed))
    run_to_end(_eval_cmd(killed, world), env, log)
    return full, killed, at_kill


@pytest.mark.slow  # five `cidjax evaluate` subprocesses
def test_killed_evaluate_resumes_to_the_same_results(eval_runs):
    full, killed, at_kill = eval_runs
    # Three distinct kill points, each after a written episode, none after the last.
    assert len(set(at_kill)) == KILLS and all(1 <= n < EVAL_EPISODES for n in at_kill), at_kill
    assert check_eval_files(killed) == EVAL_EPISODES
    assert _results(killed) == _results(full)
    records = _results(killed)[1]
    assert [r["episode"] for r in records] == list(range(EVAL_EPISODES))


def _record(episode: int) -> dict:
    return {"planner": "reactive", "episode": episode, "outcome": "success"}


def test_a_cut_episode_log_is_recovered_and_a_corrupt_one_refused(tmp_path):
    from cidjax.evaluation.store import EpisodeStore, read_episode_records

    fingerprint = {"suite": "adversarial", "seed": 0, "episodes": 3, "planners": ["reactive"]}
    lines = [json.dumps(_record(e), sort_keys=True) + "\n" for e in range(3)]
    # A last line cut by a kill: dropped (that episode reruns), the file rewritten whole.
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "run.json").write_text(json.dumps(fingerprint))
    (cut / "episodes.jsonl").write_text("".join(lines[:-1]) + lines[-1][:25])
    store = EpisodeStore(cut, fingerprint)
    assert len(store.records) == len(lines) - 1
    assert (cut / "episodes.jsonl").read_text() == "".join(lines[:-1])
    # A bad line that is not a cut last one, or a line that is not an episode record.
    path = tmp_path / "bad.jsonl"
    for bad in (lines[0][:25] + "\n", "[1, 2]\n", '{"planner": "reactive"}\n'):
        path.write_text(bad + "".join(lines[1:]))
        with pytest.raises(UserError, match=r"bad.jsonl:1 is not .*delete that line"):
            read_episode_records(path)
    path.write_text("".join(lines) + lines[0][:25] + "\n")  # not cut: it has its newline
    with pytest.raises(UserError, match=r"bad.jsonl:4 is not valid JSON"):
        read_episode_records(path)


# ------------------------------------------------------------------------- train


def _train_cmd(config: Path, workdir: Path, cache: Path) -> list[str]:
    return _cidjax("train", str(config), "--workdir", str(workdir), "--cache-dir", str(cache))


def _checkpoint_steps(workdir: Path) -> list[int]:
    folder = workdir / "checkpoints"
    return (
        sorted(int(p.name) for p in folder.iterdir() if p.name.isdigit()) if folder.exists() else []
    )


def check_train_files(workdir: Path) -> int:
    """metrics.json parses, the latest checkpoint restores; returns its epoch."""
    import orbax.checkpoint as ocp

    json.loads((workdir / "metrics.json").read_text())
    manager = ocp.CheckpointManager((workdir / "checkpoints").absolute())
    step = manager.latest_step()
    assert step is not None
    item = manager.restore(step, args=ocp.args.StandardRestore())
    manager.close()
    assert int(item["epoch"]) == step
    assert all(np.all(np.isfinite(np.asarray(leaf))) for leaf in item["leaves"])
    return step


def _train_results(workdir: Path) -> tuple[dict, dict[str, np.ndarray]]:
    metrics = json.loads((workdir / "metrics.json").read_text())
    metrics.pop("resumed_from_epoch")
    for row in metrics["epochs"]:
        row.pop("seconds")
    with np.load(workdir / "classifier.npz") as data:
        arrays = {k: data[k] for k in data.files}
    return metrics, arrays


@pytest.fixture(scope="module")
def train_runs(tmp_path_factory, env):
    """(uninterrupted workdir, killed-and-resumed workdir, checkpoint epoch at each kill)."""
    root = tmp_path_factory.mktemp("train")
    config = root / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY_TRAIN))
    cache, log = root / "cache", root / "log.txt"
    full, killed = root / "full", root / "killed"
    run_to_end(_train_cmd(config, full, cache), env, log)
    at_kill = []
    for k in range(1, KILLS + 1):
        was_killed = run_until(
            _train_cmd(config, killed, cache), env, lambda k=k: k in _checkpoint_steps(killed), log
        )
        assert was_killed, f"the run ended before kill point {k}"
        assert not (killed / "classifier.npz").exists()
        at_kill.append(check_train_files(killed))
    run_to_end(_train_cmd(config, killed, cache), env, log)
    return full, killed, at_kill


@pytest.mark.slow  # five `cidjax train` subprocesses
def test_killed_train_resumes_to_the_same_weights_and_metrics(train_runs):
    full, killed, at_kill = train_runs
    assert len(set(at_kill)) == KILLS and all(1 <= e < TRAIN_EPOCHS for e in at_kill), at_kill
    metrics, arrays = _train_results(killed)
    want_metrics, want_arrays = _train_results(full)
    assert metrics == want_metrics
    assert sorted(arrays) == sorted(want_arrays)
    for name, value in want_arrays.items():
        np.testing.assert_array_equal(arrays[name], value, err_msg=name)
    assert [r["epoch"] for r in metrics["epochs"]] == list(range(1, TRAIN_EPOCHS + 1))


def test_a_corrupted_checkpoint_is_a_user_error(tmp_path):
    """What `cidjax train` meets when it resumes from a damaged checkpoint
    (`TrainCheckpoints.restore_latest`, called by `train_and_evaluate`)."""
    from cidjax.inference.checkpoints import TrainCheckpoints

    state = {"w": np.arange(6, dtype=np.float32), "b": np.ones((2, 3), np.float32)}
    manager = TrainCheckpoints(tmp_path / "checkpoints")
    for epoch in (1, 2):
        manager.save(epoch, state)
    restored, epoch = manager.restore_latest(state)
    assert epoch == 2 and np.array_equal(restored["w"], state["w"])
    for path in (tmp_path / "checkpoints" / "2").rglob("*"):
        if path.is_file() and path.stat().st_size > 0 and "metadata" not in path.name:
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(UserError, match=r"checkpoint .*/2 cannot be read.*delete that"):
        manager.restore_latest(state)
    manager.close()
    # The recovery the message names: without that folder the previous checkpoint is used.
    shutil.rmtree(tmp_path / "checkpoints" / "2")
    manager = TrainCheckpoints(tmp_path / "checkpoints")
    assert manager.restore_latest(state)[1] == 1
    manager.close()
