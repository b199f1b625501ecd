"""LSTMClassifier input options: the in-model window deltas, their statistics, export/load."""

import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from cidjax.inference.checkpoints import export_classifier, load_classifier
from cidjax.inference.models import ModelConfig, make_model, window_deltas


def _windows(n=64, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.uniform(1.0, 3.5, (n, 1, 3)).astype(np.float32)
    return base + 0.1 * rng.standard_normal((n, 4, 3)).astype(np.float32)


def test_window_deltas():
    w = jnp.arange(2 * 4 * 3, dtype=jnp.float32).reshape(2, 4, 3) ** 2
    d = window_deltas(w)
    assert d.shape == (2, 3, 3)
    np.testing.assert_allclose(d[:, 1], w[:, 2] - w[:, 1])


def test_fit_normalisation_fits_delta_statistics():
    w = _windows()
    model = make_model(ModelConfig(3, 4, hidden=8, head=8, deltas=True), 0)
    model.fit_normalisation(w)
    d = np.diff(w, axis=1).reshape(-1, 3)
    np.testing.assert_allclose(model.mean[...], w.reshape(-1, 3).mean(0), rtol=1e-5)
    np.testing.assert_allclose(model.delta_std[...], d.std(0), rtol=1e-4)
    assert model(jnp.asarray(w)).shape == (64, 4)


def test_the_delta_channel_reaches_the_output():
    """Shifting only the delta statistics changes the logits: the channel is wired in."""
    model = make_model(ModelConfig(3, 4, hidden=8, head=0, deltas=True), 0)
    model.fit_normalisation(_windows())
    w = jnp.asarray(_windows(2, seed=1))
    before = np.asarray(model(w))
    model.delta_mean[...] = model.delta_mean[...] + 1.0
    assert not np.allclose(model(w), before)


def test_delta_model_needs_delta_statistics():
    model = make_model(ModelConfig(3, 4, hidden=8, head=8, deltas=True), 0)
    with pytest.raises(ValueError, match="deltas=True needs delta_mean"):
        model.set_normalisation(np.zeros(3), np.ones(3))


@pytest.mark.parametrize("deltas", [False, True])
def test_export_load_round_trip(tmp_path, deltas):
    model = make_model(ModelConfig(3, 4, hidden=8, head=8, deltas=deltas), 0)
    model.fit_normalisation(_windows())
    path = tmp_path / "clf.npz"
    export_classifier(path, model, task="style", prior=np.full(4, 0.25), forgetting=0.8)
    clf = load_classifier(path)
    w = jnp.asarray(_windows(5, seed=2))
    expected = np.asarray(nnx.softmax(model(w), axis=-1))
    np.testing.assert_allclose(clf.probs(w), expected, rtol=1e-5, atol=1e-6)


def test_paper_model_file_has_no_deltas_key_and_loads(tmp_path):
    """Without deltas, the npz is as before the option existed (old files load the same)."""
    import json

    model = make_model(ModelConfig(3, 4, hidden=8, head=8), 0)
    path = tmp_path / "old.npz"
    export_classifier(path, model, task="style", prior=np.full(4, 0.25), forgetting=0.8)
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        assert "deltas" not in meta["model"]
        assert not any("delta" in k for k in data.files)
    assert load_classifier(path).probs(jnp.zeros((1, 4, 3))).shape == (1, 4)


def test_fingerprint_without_deltas_is_unchanged():
    """Configs without deltas keep the fingerprint they had (old workdirs still resume)."""
    import json

    from cidjax.inference.checkpoints import WEIGHTS_DIR
    from cidjax.inference.config import load_config

    config = load_config("configs/inference/intent.yaml")
    assert not config.model.deltas
    with np.load(WEIGHTS_DIR / "intent.npz") as data:  # trained before the option existed
        assert config.fingerprint() == json.loads(str(data["meta"]))["fingerprint"]


def test_a_two_second_window_model_keeps_its_window_through_export(tmp_path):
    """`window_steps` travels in the file; a 1 s file has no such key; a classifier refuses
    windows of another length, naming the shape it needs."""
    import json

    model = make_model(ModelConfig(3, 4, hidden=8, head=8, window_steps=8), 0)
    path = tmp_path / "w8.npz"
    export_classifier(path, model, task="style", prior=np.full(4, 0.25), forgetting=0.8)
    clf = load_classifier(path)
    assert clf.window_steps == 8
    w = jnp.asarray(np.random.default_rng(3).normal(size=(5, 8, 3)), jnp.float32)
    np.testing.assert_allclose(clf.probs(w), nnx.softmax(model(w), axis=-1), rtol=1e-5)
    with pytest.raises(ValueError, match=r"must have shape \[B, 8, 3\].*got \(5, 4, 3\)"):
        clf.probs(w[:, 4:])
    paper = tmp_path / "w4.npz"
    export_classifier(
        paper,
        make_model(ModelConfig(3, 4, hidden=8, head=8), 0),
        task="style",
        prior=np.full(4, 0.25),
        forgetting=0.8,
    )
    with np.load(paper) as data:
        assert "window_steps" not in json.loads(str(data["meta"]))["model"]
    assert load_classifier(paper).window_steps == 4
