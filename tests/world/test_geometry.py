"""Oriented-rectangle collisions: touching, overlapping at an angle, clear."""

import jax.numpy as jnp
import numpy as np

from cidjax.geometry import boxes_overlap, pairwise_overlaps

L, W = 4.5, 1.8


def overlap(x2, y2, h2, h1=0.0):
    return bool(boxes_overlap(0.0, 0.0, h1, L, W, x2, y2, h2, L, W))


def test_touching_is_not_a_collision():
    assert not overlap(L, 0.0, 0.0)  # bumper to bumper
    assert not overlap(0.0, W, 0.0)  # side by side
    assert overlap(L - 0.01, 0.0, 0.0)
    assert overlap(0.0, W - 0.01, 0.0)


def test_clear():
    assert not overlap(L + 0.5, 0.0, 0.0)
    assert not overlap(0.0, 3.0, 0.0)  # adjacent lane centres
    assert not overlap(10.0, 1.0, 0.7)


def test_overlap_at_an_angle():
    # Rotated 45 deg: its corner reaches 0.5 (L + W) / sqrt(2) = 2.23 m sideways, so a box
    # 2.0 m to the side overlaps although axis-aligned boxes there would not (W = 1.8).
    assert overlap(0.0, 2.0, np.pi / 4)
    assert not overlap(0.0, 2.0, 0.0)
    # A corner-to-corner near miss that an axis-aligned bounding-box test gets wrong:
    # two boxes at 45 deg whose bounding boxes overlap but the boxes do not.
    assert not overlap(3.9, 3.9, np.pi / 4, h1=np.pi / 4)
    assert overlap(2.0, 2.0, np.pi / 4, h1=np.pi / 4)
    # T-bone: perpendicular box just touching the side vs. one cm inside.
    assert not overlap(0.0, 0.5 * W + 0.5 * L, np.pi / 2)
    assert overlap(0.0, 0.5 * W + 0.5 * L - 0.01, np.pi / 2)


def test_pairwise_masks_invalid_and_self():
    x = jnp.array([0.0, 2.0, 0.5, 30.0])
    y = jnp.zeros(4)
    h = jnp.zeros(4)
    size = jnp.full(4, L), jnp.full(4, W)
    valid = jnp.array([True, True, False, True])
    hits = pairwise_overlaps(x, y, h, *size, valid)
    expected = np.zeros((4, 4), bool)
    expected[0, 1] = expected[1, 0] = True
    np.testing.assert_array_equal(hits, expected)
