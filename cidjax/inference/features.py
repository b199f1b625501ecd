"""Classifier input features of paper III-A/B, from any trajectory source at 0.25 s steps.

A *window* is W feature steps, computed from the W + 1 most recent poses (oldest first):
feature step k (k = 1..W) uses poses k-1 and k. The paper's window is W = 4 steps of
0.25 s = 1 s (`WINDOW_STEPS`, `POSE_HISTORY = 5`), the default everywhere; a classifier
trained on longer windows (`dataset.window_steps`) records its W (`Classifier.window_steps`).

- `dx[k] = y[k] - y[k-1]`  change in LATERAL position (m per 0.25 s; the paper's name),
- `dy[k] = x[k] - x[k-1]`  change in LONGITUDINAL position (m per 0.25 s),
- `ll[k]`, `rl[k]`         a lane exists left / right of the vehicle at pose k (0/1),
- `d_center[k]`            signed distance of pose k to its lane centre, clipped to
                           `[-w/2, w/2]` (m, positive = left of the centre).

Every delta is a true difference (no zero-padded first delta), so a window needs W + 1
valid poses; a window with any invalid pose is reported invalid, never silently padded.
Intent windows stack `[dx, dy, ll, rl, d_center]` (`f32[..., W, 5]`), style windows
`[dx, dy, d_center]` (`f32[..., W, 3]`). The functions are pure and broadcast over
trailing vehicle dimensions, so the same code builds datasets and runs online.
Feature scaling is not done here: each classifier normalises with statistics fitted
on its training set (see `cidjax.inference.models`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax import road as road_lib
from cidjax.types import HISTORY_STEPS

WINDOW_STEPS = HISTORY_STEPS
"""Feature steps of the paper's classifier window (4 x 0.25 s = 1 s), the default."""

POSE_HISTORY = WINDOW_STEPS + 1
"""Poses needed for one window of the paper's length (5): 4 true deltas."""

INTENT_FEATURES = ("dx", "dy", "ll", "rl", "d_center")
STYLE_FEATURES = ("dx", "dy", "d_center")
STYLE_FROM_INTENT = (0, 1, 4)
"""Columns of the intent features that form the style features."""


def step_features(
    x: jax.Array,
    y: jax.Array,
    left: jax.Array,
    right: jax.Array,
    d_center: jax.Array,
    lane_width: jax.Array | float,
) -> jax.Array:
    """Per-step intent features from a pose sequence and its road context.

    Args:
      x: `f32[P, ...]` longitudinal positions (m), oldest first.
      y: `f32[P, ...]` lateral positions (m), oldest first.
      left: `bool[P, ...]` a lane exists to the left at each pose.
      right: `bool[P, ...]` a lane exists to the right at each pose.
      d_center: `f32[P, ...]` signed distance to the lane centre (m).
      lane_width: lane width (m), for the clip of `d_center` to `[-w/2, w/2]`.

    Returns:
      `f32[..., P-1, 5]`: `[dx, dy, ll, rl, d_center]` for poses 1..P-1.
    """
    half = 0.5 * jnp.asarray(lane_width, jnp.float32)
    dx = y[1:] - y[:-1]
    dy = x[1:] - x[:-1]
    dc = jnp.clip(d_center[1:], -half, half)
    feats = jnp.stack(
        [
            dx.astype(jnp.float32),
            dy.astype(jnp.float32),
            left[1:].astype(jnp.float32),
            right[1:].astype(jnp.float32),
            dc.astype(jnp.float32),
        ],
        axis=-1,
    )
    return jnp.moveaxis(feats, 0, -2)


def road_context(road: road_lib.Road, x: jax.Array, y: jax.Array):
    """Road context of poses: `(left: bool, right: bool, d_center: f32)`, same shape as x."""
    left = road_lib.left_lane_exists(road, x, y)
    right = road_lib.right_lane_exists(road, x, y)
    d_center = road_lib.distance_to_lane_center(road, y)
    return left, right, d_center


def trajectory_features(road: road_lib.Road, x: jax.Array, y: jax.Array) -> jax.Array:
    """Per-step intent features of trajectories on a `Road`.

    Args:
      road: the road context (unbatched).
      x: `f32[P, ...]` longitudinal positions (m), oldest first.
      y: `f32[P, ...]` lateral positions (m), oldest first.

    Returns:
      `f32[..., P-1, 5]` intent features of poses 1..P-1.
    """
    left, right, d_center = road_context(road, x, y)
    return step_features(x, y, left, right, d_center, road.lane_width)


def intent_to_style(intent_windows: jax.Array) -> jax.Array:
    """Style features `[dx, dy, d_center]` (`f32[..., 3]`) from intent features `[..., 5]`."""
    return intent_windows[..., jnp.asarray(STYLE_FROM_INTENT)]


def last_steps(windows, window_steps: int):
    """The last `window_steps` steps of windows `[..., W', F]` with W' >= window_steps: the
    same window ends seen by a classifier of a shorter window."""
    have = windows.shape[-2]
    if have < window_steps:
        raise ValueError(
            f"windows of {have} steps are too short for a classifier of {window_steps}-step "
            f"windows (build the windows with window_steps={window_steps})"
        )
    return windows[..., have - window_steps :, :]


def check_history(history_x, history_y, history_valid=None, window_steps: int = WINDOW_STEPS):
    """Raise `ValueError` unless the history is `[window_steps + 1, V]` and shapes match."""
    poses = window_steps + 1
    if history_x.ndim != 2 or history_x.shape[0] != poses:
        raise ValueError(
            f"history_x must have shape [{poses}, V] ({poses} poses, oldest first, one "
            f"window of {window_steps} deltas); got {tuple(history_x.shape)}"
        )
    if history_y.shape != history_x.shape:
        raise ValueError(
            f"history_y shape {tuple(history_y.shape)} must equal history_x shape "
            f"{tuple(history_x.shape)}"
        )
    if history_valid is not None and history_valid.shape != history_x.shape:
        raise ValueError(
            f"history_valid shape {tuple(history_valid.shape)} must equal history_x shape "
            f"{tuple(history_x.shape)}"
        )


def window_features(
    road: road_lib.Road,
    history_x: jax.Array,
    history_y: jax.Array,
    history_valid: jax.Array | None = None,
    window_steps: int = WINDOW_STEPS,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The online window of every vehicle from its last W + 1 poses (unbatched over
    episodes; W = `window_steps`, the paper's 4).

    Args:
      road: road context.
      history_x: `f32[W+1, V]` longitudinal positions (m), oldest first, last row = now.
      history_y: `f32[W+1, V]` lateral positions (m), likewise.
      history_valid: `bool[W+1, V]` pose present (default all True).
      window_steps: W (static).

    Returns:
      `(intent f32[V, W, 5], style f32[V, W, 3], valid bool[V])`; `valid` is True where
      all W + 1 poses are present. Features of invalid windows are zeroed.
    """
    check_history(history_x, history_y, history_valid, window_steps)
    if history_valid is None:
        history_valid = jnp.ones(history_x.shape, bool)
    valid = jnp.all(history_valid, axis=0)
    # Invalid poses may hold garbage; replace them by the latest pose before differencing.
    hx = jnp.where(history_valid, history_x, history_x[-1])
    hy = jnp.where(history_valid, history_y, history_y[-1])
    intent = trajectory_features(road, hx, hy)
    intent = jnp.where(valid[:, None, None], intent, 0.0)
    return intent, intent_to_style(intent), valid


def sliding_windows(step_feats: jax.Array, step_valid: jax.Array, window_steps: int = WINDOW_STEPS):
    """All windows of `window_steps` (W) consecutive feature steps.

    Args:
      step_feats: `f32[S, V, F]` per-step features (step s uses poses s and s+1).
      step_valid: `bool[S, V]` both poses of the step are valid.
      window_steps: W (static; the paper's 4).

    Returns:
      `(windows f32[S-W+1, V, W, F], valid bool[S-W+1, V])`; window j covers steps
      j..j+W-1, i.e. poses j..j+W, and ends at pose index j+W.
    """
    n = step_feats.shape[0] - window_steps + 1
    if n <= 0:
        raise ValueError(
            f"a trajectory needs at least {window_steps + 1} poses for one window of "
            f"{window_steps} steps; got {step_feats.shape[0] + 1}"
        )
    idx = jnp.arange(n)[:, None] + jnp.arange(window_steps)[None, :]
    windows = jnp.moveaxis(step_feats[idx], 1, 2)
    valid = jnp.all(step_valid[idx], axis=1)
    return windows, valid


def add_pose_noise(
    key: jax.Array, x: jax.Array, y: jax.Array, std_x: float, std_y: float
) -> tuple[jax.Array, jax.Array]:
    """Gaussian observation noise on positions (m std, longitudinal / lateral), same shapes."""
    kx, ky = jax.random.split(key)
    return (
        x + std_x * jax.random.normal(kx, x.shape, x.dtype),
        y + std_y * jax.random.normal(ky, y.shape, y.dtype),
    )
