"""The jitted online step: shapes, validity handling, resets, no retracing, shipped weights."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import nnx

from cidjax.inference import online
from cidjax.inference.checkpoints import WEIGHTS_DIR, Classifier
from cidjax.inference.models import ModelConfig, make_model
from cidjax.road import make_road


def _untrained(task, classes, feats, prior, window_steps=4):
    config = ModelConfig(feats, classes, hidden=8, head=8, window_steps=window_steps)
    graphdef, state = nnx.split(make_model(config, 0))
    return Classifier(graphdef, state, jnp.asarray(prior), jnp.float32(0.8), task, window_steps)


@pytest.fixture(scope="module")
def setup():
    clf = online.Classifiers(
        intent=_untrained("intent", 3, 5, [0.6, 0.2, 0.2]),
        style=_untrained("style", 4, 3, [0.4, 0.2, 0.2, 0.2]),
    )
    road = make_road(3, lane_width=3.0, length=500.0)
    v = 4
    hx = jnp.tile(jnp.arange(5.0)[:, None] * 2.5, (1, v)) + jnp.arange(v) * 20.0
    hy = jnp.full((5, v), 4.5)
    return clf, road, hx, hy


def test_shapes_validity_and_reset(setup):
    clf, road, hx, hy = setup
    state = online.init_filter_state(clf, 4)
    valid = jnp.ones((5, 4), bool).at[:2, 2].set(False).at[-1, 3].set(False)
    state, ip, sp = online.online_step_jit(clf, state, hx, hy, valid, road)
    assert ip.shape == (4, 3) and sp.shape == (4, 4)
    np.testing.assert_allclose(ip.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(sp.sum(-1), 1.0, rtol=1e-5)
    np.testing.assert_allclose(ip[2], clf.intent.prior, rtol=1e-6)  # just appeared
    np.testing.assert_allclose(sp[2], clf.style.prior, rtol=1e-5)
    np.testing.assert_allclose(sp[3], clf.style.prior, rtol=1e-5)  # absent now: reset
    assert state.num_updates.tolist() == [1, 1, 0, 0]
    # First update of a fresh vehicle = the classifier's output.
    _, style_w, _ = jax.jit(lambda *a: online.features.window_features(*a))(road, hx, hy)
    np.testing.assert_allclose(sp[0], clf.style.probs(style_w)[0], rtol=1e-4)


def test_no_retrace_and_wrong_shape(setup):
    clf, road, hx, hy = setup

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, hx, hy):
        return online.online_step(clf, state, hx, hy, jnp.ones((5, 4), bool), road)

    state = online.init_filter_state(clf, 4)
    for k in range(3):
        state, _, _ = step(state, hx + k, hy)
    assert state.num_updates.tolist() == [3, 3, 3, 3]
    with pytest.raises(ValueError, match=r"history_x has 4 poses.*need 5"):
        online.online_step(clf, state, hx[1:], hy[1:], jnp.ones((4, 4), bool), road)


def test_each_classifier_reads_its_own_window(setup):
    """A 2 s style window (8 steps) beside the paper's 1 s intent window: the style LSTM
    reads all 9 poses, the intent LSTM the last 5; a vehicle missing only its oldest pose
    gets an intent belief but no style update; a 5-pose history is refused."""
    clf, road, _, _ = setup
    pair = online.Classifiers(
        intent=clf.intent, style=_untrained("style", 4, 3, [0.4, 0.2, 0.2, 0.2], 8)
    )
    assert pair.history_poses == 9
    rng = np.random.default_rng(0)
    hx = jnp.asarray(np.cumsum(rng.uniform(1, 3, (9, 4)), 0), jnp.float32)
    hy = jnp.asarray(4.5 + np.cumsum(rng.normal(0, 0.1, (9, 4)), 0), jnp.float32)
    valid = jnp.ones((9, 4), bool).at[0, 1].set(False)
    state = online.init_filter_state(pair, 4)
    state, ip, sp = online.online_step_jit(pair, state, hx, hy, valid, road)
    intent_w, _, _ = online.features.window_features(road, hx[4:], hy[4:])
    _, style_w, _ = online.features.window_features(road, hx, hy, window_steps=8)
    np.testing.assert_allclose(ip, pair.intent.probs(intent_w), rtol=1e-5)
    np.testing.assert_allclose(sp[0], pair.style.probs(style_w)[0], rtol=1e-4)
    assert state.num_updates.tolist() == [1, 0, 1, 1]
    np.testing.assert_allclose(sp[1], pair.style.prior, rtol=1e-5)
    with pytest.raises(ValueError, match=r"history_x has 5 poses.*\(4 and 8 steps\) need 9"):
        online.online_step(pair, state, hx[4:], hy[4:], valid[4:], road)


def test_shipped_weights_load():
    clf = online.load_default_classifiers()
    assert clf.intent.task == "intent" and clf.style.task == "style"
    assert (WEIGHTS_DIR / "style.npz").stat().st_size < 300_000
