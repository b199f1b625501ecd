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


def _reference_overlap(x1, y1, h1, l1, w1, x2, y2, h2, l2, w2):
    """The textbook separating-axis test in float64: both boxes projected on all four
    axes, and the smallest (overlap - reach) margin, for comparison away from touching."""
    corners = []
    for x, y, h, length, width in ((x1, y1, h1, l1, w1), (x2, y2, h2, l2, w2)):
        x, y, h, length, width = np.broadcast_arrays(x, y, h, length, width)
        c, s = np.cos(h), np.sin(h)
        signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]])
        local = signs * np.stack([0.5 * length, 0.5 * width], -1)[..., None, :]  # [n, 4, 2]
        world_x = x[..., None] + c[..., None] * local[..., 0] - s[..., None] * local[..., 1]
        world_y = y[..., None] + s[..., None] * local[..., 0] + c[..., None] * local[..., 1]
        corners.append(np.stack([world_x, world_y], -1))
    gaps = []
    for h in (h1, h2):
        for ax in (np.stack([np.cos(h), np.sin(h)], -1), np.stack([-np.sin(h), np.cos(h)], -1)):
            p1 = np.einsum("...kj,...j->...k", corners[0], ax)
            p2 = np.einsum("...kj,...j->...k", corners[1], ax)
            gaps.append(np.maximum(p1.min(-1) - p2.max(-1), p2.min(-1) - p1.max(-1)))
    gap = np.max(gaps, axis=0)  # > 0: separated on some axis
    return gap < 0, np.abs(gap)


def test_overlap_matches_the_textbook_separating_axis_test():
    rng = np.random.default_rng(0)
    n = 20_000
    h1, h2 = rng.uniform(-np.pi, np.pi, (2, n))
    x2, y2 = rng.uniform(-6.0, 6.0, (2, n))
    l1, l2 = rng.uniform(3.0, 6.0, (2, n))
    w1, w2 = rng.uniform(1.5, 2.5, (2, n))
    expected, margin = _reference_overlap(0.0, 0.0, h1, l1, w1, x2, y2, h2, l2, w2)
    h1_32, h2_32 = jnp.asarray(h1, jnp.float32), jnp.asarray(h2, jnp.float32)
    got = np.asarray(boxes_overlap(0.0, 0.0, h1_32, l1, w1, x2, y2, h2_32, l2, w2))
    clear = margin > 1e-3  # float32 and the touch tolerance decide the near-touching ones
    assert 0.2 < expected[clear].mean() < 0.8  # both outcomes are well represented
    np.testing.assert_array_equal(got[clear], expected[clear])
