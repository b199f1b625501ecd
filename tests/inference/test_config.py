"""Config parsing: unknown keys, wrong types, bad values are errors naming the key."""

import pytest

from cidjax.inference.config import TrainConfig, from_dict, load_config


def test_shipped_configs_load():
    assert load_config("configs/inference/style.yaml").task == "style"
    assert load_config("configs/inference/intent.yaml").task == "intent"


@pytest.mark.parametrize("task", ["style", "intent"])
def test_shipped_weights_match_shipped_config(task):
    """The shipped npz was trained from the shipped config (same model section, seed)."""
    import json

    import numpy as np

    from cidjax.inference.checkpoints import WEIGHTS_DIR

    config = load_config(f"configs/inference/{task}.yaml")
    with np.load(WEIGHTS_DIR / f"{task}.npz") as data:
        meta = json.loads(str(data["meta"]))
    model = {"deltas": False, **meta["model"]}
    for key in ("hidden", "num_layers", "head", "deltas"):
        assert model[key] == getattr(config.model, key), key
    assert meta["forgetting"] == config.filter_forgetting
    assert meta["fingerprint"] == config.fingerprint()  # everything but the epochs


@pytest.mark.parametrize(
    "data, match",
    [
        ({"task": "style", "epoch": 3}, "unknown config key epoch"),
        ({"task": "style", "optimizer": {"lr": 1.0}}, "unknown config key optimizer.lr"),
        ({"task": "style", "epochs": "ten"}, "epochs must be an integer"),
        ({"task": "style", "epochs": 2.5}, "epochs must be an integer"),
        ({"task": "style", "optimizer": {"learning_rate": "x"}}, "optimizer.learning_rate"),
        ({"task": "style", "dataset": {"split": [0.5, 0.5]}}, "dataset.split"),
        ({"task": "style", "dataset": {"num_vehicles": True}}, "dataset.num_vehicles"),
        ({"task": "speed"}, "task must be one of"),
        ({"epochs": 3}, "missing required config key task"),
        ({"task": "style", "optimizer": {"schedule": "step"}}, "optimizer.schedule"),
        ({"task": "style", "model": 3}, "model must be a mapping"),
        ({"task": "style", "model": {"deltas": 1}}, "model.deltas must be true/false"),
        ({"task": "style", "dataset": {"window_steps": 1}}, "dataset.window_steps must be"),
        (
            {"task": "style", "dataset": {"window_steps": 8, "episode_steps": 9}},
            r"dataset.episode_steps must be >= 10 \(windows of 8 steps\)",
        ),
    ],
)
def test_bad_config(data, match):
    with pytest.raises(ValueError, match=match):
        from_dict(TrainConfig, data)


def test_missing_config_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="config file not found"):
        load_config(tmp_path / "none.yaml")


def test_fingerprint_ignores_epochs():
    a = from_dict(TrainConfig, {"task": "style", "epochs": 2})
    b = from_dict(TrainConfig, {"task": "style", "epochs": 5})
    c = from_dict(TrainConfig, {"task": "style", "seed": 1})
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()


def test_window_steps_enters_the_cache_key_only_when_not_the_papers():
    """Configs from before `dataset.window_steps` keep their cache files and fingerprints."""
    paper = from_dict(TrainConfig, {"task": "style"})
    same = from_dict(TrainConfig, {"task": "style", "dataset": {"window_steps": 4}})
    longer = from_dict(TrainConfig, {"task": "style", "dataset": {"window_steps": 8}})
    assert "window_steps" not in paper.dataset.to_key_dict()
    assert same.dataset.key() == paper.dataset.key() and same.fingerprint() == paper.fingerprint()
    assert longer.dataset.key() != paper.dataset.key()
    assert longer.fingerprint() != paper.fingerprint()
