"""Tiny end-to-end training: metrics, determinism, resume after interruption, checkpoints."""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.inference.checkpoints import load_classifier
from cidjax.inference.train import train_and_evaluate


def tiny(base, **changes):
    return dataclasses.replace(base, **changes)


def test_run_writes_metrics_and_checkpoint(tiny_run, tiny_config, tiny_cache):
    from cidjax.inference.datasets import load_dataset
    from cidjax.inference.report import lstm_probs

    workdir, result = tiny_run
    assert [e["epoch"] for e in result["epochs"]] == [1, 2, 3]
    on_disk = json.loads((workdir / "metrics.json").read_text())
    assert on_disk["test"]["accuracy"] == result["test"]["accuracy"]
    # The recorded test accuracy is the exported classifier's on the test split (whether
    # training learns at all: tests/inference/test_claims.py).
    clf = load_classifier(workdir)
    x, y = load_dataset(tiny_config.dataset, tiny_cache).test.task_arrays("style")
    accuracy = float(np.mean(lstm_probs(clf, x).argmax(-1) == y))
    assert result["test"]["accuracy"] == pytest.approx(accuracy, abs=1e-6)
    assert result["test"]["n"] == len(y)
    assert clf.task == "style"
    probs = clf.probs(jnp.zeros((3, 4, 3)))
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(float(clf.prior.sum()), 1.0, rtol=1e-5)


def test_same_seed_same_metrics(tiny_run, tiny_config, tmp_path, tiny_cache):
    _, first = tiny_run
    again = train_and_evaluate(tiny_config, tmp_path, cache_dir=tiny_cache, progress=False)
    assert again["epochs"][-1]["train_loss"] == first["epochs"][-1]["train_loss"]
    assert again["test"] == first["test"]


def test_resume_after_interruption_keeps_finished_epochs(
    tiny_run, tiny_config, tmp_path, tiny_cache
):
    _, uninterrupted = tiny_run

    class Interrupt(Exception):
        pass

    def stop_after_two(epoch, _row):
        if epoch == 2:
            raise Interrupt

    with pytest.raises(Interrupt):
        train_and_evaluate(
            tiny_config,
            tmp_path,
            cache_dir=tiny_cache,
            progress=False,
            epoch_callback=stop_after_two,
        )
    seen = []
    resumed = train_and_evaluate(
        tiny_config,
        tmp_path,
        cache_dir=tiny_cache,
        progress=False,
        epoch_callback=lambda e, r: seen.append(e),
    )
    assert resumed["resumed_from_epoch"] == 2
    assert seen == [3]  # only the unfinished epoch ran again
    assert [e["epoch"] for e in resumed["epochs"]] == [1, 2, 3]
    for a, b in zip(resumed["epochs"], uninterrupted["epochs"], strict=True):
        assert a["train_loss"] == b["train_loss"] and a["val_accuracy"] == b["val_accuracy"]
    assert resumed["test"] == uninterrupted["test"]


def test_resume_refuses_other_config(tiny_run, tiny_config, tiny_cache):
    workdir, _ = tiny_run
    other = tiny(tiny_config, seed=1)
    with pytest.raises(ValueError, match="another config"):
        train_and_evaluate(other, workdir, cache_dir=tiny_cache, progress=False)


def test_missing_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="classifier checkpoint not found"):
        load_classifier(tmp_path / "nothing")


def test_corrupt_checkpoint(tmp_path):
    path = tmp_path / "bad.npz"
    np.savez(path, foo=np.zeros(3))
    with pytest.raises(ValueError, match="not a cidjax classifier"):
        load_classifier(path)


def test_wrong_window_shape(tiny_run):
    clf = load_classifier(tiny_run[0])
    with pytest.raises(ValueError, match=r"feature windows must have shape \[B, 4, 3\]"):
        clf.probs(jnp.zeros((2, 4, 5)))
    with pytest.raises(ValueError, match="feature windows"):
        clf.probs(jnp.zeros((2, 3, 3)))


def test_a_longer_window_is_trained_and_recorded(tiny_config, tmp_path, tiny_cache):
    """`dataset.window_steps: 6` builds 6-step windows ending at the labelled pose, trains
    on them and writes a classifier that reads 6 steps."""
    from cidjax.inference.datasets import load_dataset

    config = tiny(tiny_config, epochs=1, dataset=tiny(tiny_config.dataset, window_steps=6))
    test = load_dataset(config.dataset, tiny_cache).test
    paper = load_dataset(tiny_config.dataset, tiny_cache).test
    assert test.windows.shape[1:] == (6, 5) and int(test.t_end.min()) == 6
    ends = {(e, v, t) for e, v, t in zip(paper.episode, paper.vehicle, paper.t_end, strict=True)}
    assert all(
        (e, v, t) in ends for e, v, t in zip(test.episode, test.vehicle, test.t_end, strict=True)
    )
    result = train_and_evaluate(config, tmp_path, cache_dir=tiny_cache, progress=False)
    clf = load_classifier(tmp_path)
    assert clf.window_steps == 6 and result["test"]["n"] == len(test.windows)
