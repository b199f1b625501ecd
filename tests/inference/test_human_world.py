"""`dataset.world` and the classifiers trained on the human-like world (issue 23)."""

import dataclasses

import numpy as np
import pytest

from cidjax.inference import datasets
from cidjax.inference.config import DatasetSpec, TrainConfig, from_dict, load_config
from cidjax.types import Intent, Style

HUMAN = "configs/world/human.yaml"


def test_world_key_defaults_keep_the_old_keys():
    """Configs without the new keys keep their dataset keys and fingerprints (so the
    shipped weights still match their configs and old caches are found)."""
    plain = DatasetSpec()
    spelled = DatasetSpec(desired_speed=(4.0, 14.0), intensity=(0.8, 1.2), row_spacing=35.0)
    assert plain.key() == spelled.key() == "ab3b1c34cdd40c4d"  # as before the keys
    assert "world" not in plain.to_key_dict()
    human = dataclasses.replace(plain, world=HUMAN)
    assert datasets.cache_key(human) != datasets.cache_key(plain)
    assert datasets.cache_key(human).split("-")[-1] != datasets.cache_key(plain).split("-")[-1]
    # The fingerprint hashes the world's content, not how its path is written.
    a = from_dict(TrainConfig, {"task": "style", "dataset": {"world": HUMAN}})
    b = from_dict(TrainConfig, {"task": "style", "dataset": {"world": "./" + HUMAN}})
    c = from_dict(TrainConfig, {"task": "style"})
    assert a.fingerprint() == b.fingerprint() != c.fingerprint()
    assert load_config("configs/inference/style-human.yaml").dataset.world == HUMAN


@pytest.mark.parametrize(
    "data, match",
    [
        ({"world": "none.yaml"}, r"dataset.world 'none.yaml': world config not found"),
        ({"world": 3}, "dataset.world must be a string"),
        ({"generator": "synthetic", "world": HUMAN}, "dataset.world applies to generator: world"),
        ({"desired_speed": [0, 10]}, r"dataset.desired_speed must be \[lo, hi\]"),
        ({"intensity": [1.2]}, r"dataset.intensity must be \[lo, hi\]"),
        ({"row_spacing": 10}, "dataset.row_spacing must be >= 20"),
    ],
)
def test_bad_dataset_world_keys(data, match):
    with pytest.raises(ValueError, match=match):
        from_dict(TrainConfig, {"task": "style", "dataset": data})


@pytest.mark.slow  # 13 s with a warm compile cache, 34 s cold (26 s compiling the rollout)
def test_human_world_dataset_and_shipped_human_weights(tmp_path):
    """A dataset of the human world has normal drivers off their lane centre while keeping
    their lane (the default world's sit on it), and the classifiers trained on that world
    (`weights/human/`, 2 s windows) reach 0.85 on its unseen episodes (measured: style
    0.944 of 1024 windows, intent 0.912 of 193; on their full in-world test splits 0.930
    and 0.904)."""
    from cidjax.inference.checkpoints import WEIGHTS_DIR, load_classifier
    from cidjax.inference.report import lstm_probs

    spec = DatasetSpec(
        world=HUMAN, desired_speed=(3.0, 20.0), num_episodes=8, episode_steps=40,
        num_vehicles=8, seed=77, split=(0.25, 0.25, 0.5), window_steps=8,
    )  # fmt: skip
    data = datasets.load_dataset(spec, tmp_path)
    ws = data.test
    normal_keep = (ws.style == Style.NORMAL) & (ws.intent == Intent.LANE_KEEP)
    d_center = np.abs(ws.windows[normal_keep][..., 4])
    assert normal_keep.sum() > 100
    assert np.median(d_center) > 0.1  # metres; exactly 0 in the default world

    style = load_classifier(WEIGHTS_DIR / "human" / "style.npz")
    intent = load_classifier(WEIGHTS_DIR / "human" / "intent.npz")
    x, y = ws.task_arrays("style")
    assert np.mean(lstm_probs(style, x).argmax(-1) == y) >= 0.85
    x, y = ws.task_arrays("intent")
    assert np.mean(lstm_probs(intent, x).argmax(-1) == y) >= 0.85


def test_human_report_test_sets_and_settling():
    """The shifted specs lie outside the training ranges; keep windows right after a lane
    change are left out of the keep share."""
    from cidjax.inference import human_report as hr

    train = load_config("configs/inference/style-human.yaml").dataset
    for name in hr.SHIFTED:
        s = hr.shifted_spec(train, name)
        assert s.world == hr.SHIFTED_WORLD and s.row_spacing < train.row_spacing
        assert s.desired_speed[0] >= train.desired_speed[1] or (
            s.desired_speed[1] <= train.desired_speed[0]
        )
        assert s.intensity[0] >= train.intensity[1] or s.intensity[1] <= train.intensity[0]
    assert hr.shifted_spec(train, "only-fast").world == train.world
    n = 8
    intent = np.array([1, 1, 0, 0, 0, 0, 0, 0], np.int32)  # a left change ends at t = 5
    ws = datasets.WindowSet(
        windows=np.zeros((n, 4, 5), np.float32), intent=intent,
        style=np.zeros(n, np.int32), episode=np.zeros(n, np.int32),
        vehicle=np.ones(n, np.int32), t_end=np.arange(4, 4 + n, dtype=np.int32),
        intent_keep=np.ones(n, bool),
    )  # fmt: skip
    assert hr.settling_keep(ws).tolist() == [False, False, True, True, True, True, False, False]
    both = hr.pooled_datasets([ws, ws])
    assert len(both) == 2 * n and set(both.episode.tolist()) == {0, 1}
