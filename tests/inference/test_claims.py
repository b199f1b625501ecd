"""Tests that guard the inference claims (issue 25).

- The shipped weights (`cidjax/inference/weights/`) reach their Table I accuracy
  (docs/inference.md: style 0.919, intent 0.940 on the held-out test episodes) on a
  small held-out world dataset of another seed than the training data's (seed 0): the
  accuracy must be within `MARGIN` of the stated figure.
- Training learns: a small synthetic run ends well above chance and above the majority
  class of its training windows.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cidjax.inference.checkpoints import WEIGHTS_DIR, load_classifier
from cidjax.inference.config import TrainConfig, from_dict, load_config
from cidjax.inference.report import lstm_probs

STATED = {"style": 0.919, "intent": 0.940}
"""Table I LSTM accuracies (docs/inference.md, README)."""
MARGIN = 0.04
"""How far below `STATED` the small held-out set may land. Its windows come from 24
episodes x 8 drivers, and a driver's windows are not independent (one style per
driver), so the accuracy of this set spreads by about a point or two around the
figure of the 80-episode test split; 0.04 is above that spread and below the gap to
the next-best classifier of Table I (TSF: 0.806 / 0.795)."""
HELD_OUT_SEED = 2025
"""Generation seed of the held-out set (the shipped weights trained on seed 0)."""


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    """A small world dataset like the shipped configs' (same generator, world, balance),
    24 episodes of seed `HELD_OUT_SEED`: all its windows are unseen."""
    from cidjax.inference.datasets import load_dataset

    spec = load_config(Path(__file__).parents[2] / "configs/inference/style.yaml").dataset
    spec = dataclasses.replace(spec, num_episodes=24, seed=HELD_OUT_SEED, split=(0.8, 0.1, 0.1))
    return load_dataset(spec, tmp_path_factory.mktemp("held-out"))


@pytest.mark.parametrize("task", ["style", "intent"])
def test_shipped_weights_reach_their_stated_accuracy(held_out, task):
    windows, labels = [], []
    for name in ("train", "val", "test"):
        x, y = held_out.split(name).task_arrays(task)
        windows.append(x)
        labels.append(y)
    x, y = np.concatenate(windows), np.concatenate(labels)
    assert len(y) > 1000
    accuracy = float(
        np.mean(lstm_probs(load_classifier(WEIGHTS_DIR / f"{task}.npz"), x).argmax(-1) == y)
    )
    print(f"{task}: held-out accuracy {accuracy:.3f} on {len(y)} windows (stated {STATED[task]})")
    assert accuracy >= STATED[task] - MARGIN, accuracy


LEARN = {
    "seed": 0,
    "epochs": 5,
    "batch_size": 64,
    "model": {"hidden": 16, "num_layers": 1, "head": 16},
    "optimizer": {"learning_rate": 0.01},
    "dataset": {
        "generator": "synthetic",
        "num_episodes": 32,
        "episode_steps": 32,
        "num_vehicles": 6,
    },
}
"""A synthetic run small enough for the default test run that still learns."""


@pytest.mark.parametrize(
    "task",
    # The intent run is slow only for the CI budget (each run costs a training compile).
    ["style", pytest.param("intent", marks=pytest.mark.slow)],
)
def test_training_learns_above_chance_and_the_majority_class(tmp_path, task):
    from cidjax.inference.train import train_and_evaluate

    config = from_dict(TrainConfig, {**LEARN, "task": task})
    result = train_and_evaluate(config, tmp_path, cache_dir=tmp_path / "cache", progress=False)
    counts = np.asarray(result["class_counts_train"], float)
    chance, majority = 1.0 / len(counts), float(counts.max() / counts.sum())
    accuracy = result["test"]["accuracy"]
    print(f"{task}: test accuracy {accuracy:.3f}, chance {chance:.2f}, majority {majority:.2f}")
    assert accuracy >= max(majority, chance) + 0.2, (accuracy, majority)
    losses = [row["train_loss"] for row in result["epochs"]]
    assert losses[-1] < 0.7 * losses[0], losses
