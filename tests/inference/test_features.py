"""Feature values on hand-computed tracks, window validity and shape errors."""

import jax.numpy as jnp
import numpy as np
import pytest

from cidjax.inference import features as feat
from cidjax.road import make_road


@pytest.fixture(scope="module")
def road():
    # Lanes 0, 1, 2 of 3 m; lane 2 only exists for x in [0, 100].
    return make_road(3, lane_width=3.0, length=500.0, lane_end_x=[500.0, 500.0, 100.0])


def test_window_features_hand_computed(road):
    # Vehicle 0: drifts left 0.5 m per step at 10 m/s in lane 1 (centre 4.5), x passes 100.
    # Vehicle 1: straight in lane 0 at y = 1.0 (d_center = -0.5).
    hx = np.array([[90.0, 0.0], [92.5, 1.0], [95.0, 2.0], [97.5, 3.0], [100.5, 4.0]])
    hy = np.array([[3.5, 1.0], [4.0, 1.0], [4.5, 1.0], [5.0, 1.0], [5.5, 1.0]])
    intent, style, valid = feat.window_features(road, jnp.asarray(hx), jnp.asarray(hy))
    assert intent.shape == (2, 4, 5) and style.shape == (2, 4, 3)
    assert bool(valid.all())
    expected_v0 = np.array(
        [
            # dx (lateral), dy (longitudinal), ll, rl, d_center
            [0.5, 2.5, 1, 1, -0.5],
            [0.5, 2.5, 1, 1, 0.0],
            [0.5, 2.5, 1, 1, 0.5],
            [0.5, 3.0, 0, 1, 1.0],  # x = 100.5: lane 2 has ended
        ]
    )
    np.testing.assert_allclose(intent[0], expected_v0, atol=1e-5)
    expected_v1 = np.array([[0.0, 1.0, 1, 0, -0.5]] * 4)
    np.testing.assert_allclose(intent[1], expected_v1, atol=1e-5)
    np.testing.assert_allclose(style, intent[..., [0, 1, 4]])


def test_d_center_clipped_and_lane_flags_at_edges(road):
    # y beyond the leftmost lane's edge: d_center clipped to +w/2, no left lane.
    hx = jnp.zeros((5, 1)) + jnp.arange(5.0)[:, None]
    hy = jnp.full((5, 1), 9.8)
    intent, _, _ = feat.window_features(road, hx, hy)
    np.testing.assert_allclose(intent[0, :, 4], 1.5)
    np.testing.assert_allclose(intent[0, :, 2], 0.0)
    np.testing.assert_allclose(intent[0, :, 3], 1.0)


def test_invalid_pose_invalidates_window(road):
    hx = jnp.tile(jnp.arange(5.0)[:, None], (1, 2))
    hy = jnp.full((5, 2), 1.5)
    hv = jnp.ones((5, 2), bool).at[0, 1].set(False)
    intent, _, valid = feat.window_features(road, hx, hy, hv)
    assert valid.tolist() == [True, False]
    assert float(jnp.abs(intent[1]).sum()) == 0.0


@pytest.mark.parametrize("shape", [(4, 3), (6, 3), (5,)])
def test_wrong_history_shape_raises(road, shape):
    with pytest.raises(ValueError, match="history_x must have shape"):
        feat.window_features(road, jnp.zeros(shape), jnp.zeros(shape))


def test_sliding_windows_match_online_windows(road):
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.uniform(1, 3, (12, 3)), 0)
    y = 4.5 + np.cumsum(rng.normal(0, 0.2, (12, 3)), 0)
    steps = jnp.moveaxis(feat.trajectory_features(road, jnp.asarray(x), jnp.asarray(y)), -2, 0)
    wins, valid = feat.sliding_windows(steps, jnp.ones(steps.shape[:2], bool))
    assert wins.shape == (8, 3, 4, 5) and bool(valid.all())
    online, _, _ = feat.window_features(road, jnp.asarray(x[3:8]), jnp.asarray(y[3:8]))
    np.testing.assert_allclose(wins[3], online, atol=1e-6)


def test_noise_is_reproducible():
    import jax

    x = jnp.zeros((5, 2))
    a = feat.add_pose_noise(jax.random.key(1), x, x, 0.1, 0.05)
    b = feat.add_pose_noise(jax.random.key(1), x, x, 0.1, 0.05)
    np.testing.assert_array_equal(a[0], b[0])
    assert float(jnp.std(a[0])) > 0


def test_two_second_windows_match_the_online_window(road):
    """`sliding_windows(..., 8)` and `window_features(..., window_steps=8)` agree, and
    `last_steps` of a 2 s window is the 1 s window ending at the same pose."""
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.uniform(1, 3, (14, 2)), 0)
    y = 4.5 + np.cumsum(rng.normal(0, 0.2, (14, 2)), 0)
    steps = jnp.moveaxis(feat.trajectory_features(road, jnp.asarray(x), jnp.asarray(y)), -2, 0)
    wins, valid = feat.sliding_windows(steps, jnp.ones(steps.shape[:2], bool), 8)
    assert wins.shape == (6, 2, 8, 5) and bool(valid.all())
    online, _, _ = feat.window_features(road, jnp.asarray(x[2:11]), jnp.asarray(y[2:11]), None, 8)
    np.testing.assert_allclose(wins[2], online, atol=1e-6)
    short, _, _ = feat.window_features(road, jnp.asarray(x[6:11]), jnp.asarray(y[6:11]))
    np.testing.assert_allclose(feat.last_steps(online, 4), short, atol=1e-6)
    with pytest.raises(ValueError, match="windows of 4 steps are too short"):
        feat.last_steps(short, 8)
    with pytest.raises(ValueError, match=r"history_x must have shape \[9, V\]"):
        feat.window_features(road, jnp.asarray(x[:5]), jnp.asarray(y[:5]), None, 8)
