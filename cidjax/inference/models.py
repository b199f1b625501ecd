"""Flax NNX LSTM classifiers for intents (3 classes) and driving styles (4 classes).

`LSTMClassifier` maps a batch of windows `f32[B, W, F]` (the paper's W = 4 steps, 1 s;
`ModelConfig.window_steps`) to logits `f32[B, C]`:
fixed input normalisation (mean/std fitted on the training set, stored in the model so
that a checkpoint is self-contained), `num_layers` stacked `nnx.RNN(OptimizedLSTMCell)`,
the last hidden state, one ReLU layer and a linear read-out.

With `deltas=True` the model also feeds the LSTM the step-to-step changes of its own
input window (`f[k] - f[k-1]`: for the style window the changes of dx, dy and d_center,
i.e. lateral/longitudinal acceleration times dt^2), standardised with their own
training-set statistics; step 0 has no previous step and gets 0 (the mean). The input is
still the window `f32[B, W, F]`; nothing outside it is used. Why: dy is metres
per step with a spread of several m/s across drivers, so after standardisation the
changes of speed that distinguish an erratic driver are about a tenth of a unit and the
LSTM barely learns to difference them (docs/inference.md, measured).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import nnx


class FeatureStat(nnx.Variable):
    """Fixed (not trained) normalisation statistics."""


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Architecture of one classifier (static).

    Attributes:
      num_features: F, features per step (5 intent, 3 style).
      num_classes: C (3 intents, 4 styles).
      hidden: LSTM hidden size (units).
      num_layers: stacked LSTM layers (>= 1).
      head: width of the ReLU layer after the LSTM (0 = none).
      deltas: also feed the standardised step-to-step changes of the window (2F inputs).
      window_steps: W, feature steps of 0.25 s per input window (the paper's 4 = 1 s;
        set from `dataset.window_steps` by training).
    """

    num_features: int
    num_classes: int
    hidden: int = 32
    num_layers: int = 1
    head: int = 32
    deltas: bool = False
    window_steps: int = 4

    def __post_init__(self):
        for name in ("num_features", "num_classes", "hidden", "num_layers", "window_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"model.{name} must be >= 1; got {getattr(self, name)}")
        if self.head < 0:
            raise ValueError(f"model.head must be >= 0; got {self.head}")


class LSTMClassifier(nnx.Module):
    """LSTM over a short window of features; returns class logits."""

    def __init__(self, config: ModelConfig, *, rngs: nnx.Rngs):
        self.config = config
        f = config.num_features
        self.mean = FeatureStat(jnp.zeros((f,), jnp.float32))
        self.std = FeatureStat(jnp.ones((f,), jnp.float32))
        if config.deltas:
            self.delta_mean = FeatureStat(jnp.zeros((f,), jnp.float32))
            self.delta_std = FeatureStat(jnp.ones((f,), jnp.float32))
        layers = []
        size = 2 * f if config.deltas else f
        for _ in range(config.num_layers):
            cell = nnx.OptimizedLSTMCell(size, config.hidden, rngs=rngs)
            layers.append(nnx.RNN(cell, rngs=False))
            size = config.hidden
        self.layers = nnx.List(layers)
        self.head = nnx.Linear(size, config.head, rngs=rngs) if config.head else None
        self.out = nnx.Linear(config.head or size, config.num_classes, rngs=rngs)

    def __call__(self, windows: jax.Array) -> jax.Array:
        """Logits `f32[B, C]` of windows `f32[B, T, F]`."""
        h = (windows - self.mean[...]) / self.std[...]
        if self.config.deltas:
            d = (window_deltas(windows) - self.delta_mean[...]) / self.delta_std[...]
            d = jnp.concatenate([jnp.zeros_like(d[:, :1]), d], axis=1)
            h = jnp.concatenate([h, d], axis=-1)
        zeros = jnp.zeros((windows.shape[0], self.config.hidden), jnp.float32)
        for layer in self.layers:
            h = layer(h, initial_carry=(zeros, zeros))
        h = h[:, -1]
        if self.head is not None:
            h = jax.nn.relu(self.head(h))
        return self.out(h)

    def set_normalisation(self, mean, std, delta_mean=None, delta_std=None) -> None:
        """Store the training-set feature statistics (`[F]` each; std floored at 1e-3).

        `delta_mean`, `delta_std`: statistics of `window_deltas` (required iff `deltas`).
        """
        self.mean[...] = jnp.asarray(mean, jnp.float32)
        self.std[...] = jnp.maximum(jnp.asarray(std, jnp.float32), 1e-3)
        if self.config.deltas:
            if delta_mean is None or delta_std is None:
                raise ValueError("a model with deltas=True needs delta_mean and delta_std")
            self.delta_mean[...] = jnp.asarray(delta_mean, jnp.float32)
            self.delta_std[...] = jnp.maximum(jnp.asarray(delta_std, jnp.float32), 1e-3)

    def fit_normalisation(self, windows) -> None:
        """Fit every normalisation statistic on training windows `[N, W, F]` (numpy)."""
        import numpy as np

        windows = np.asarray(windows, np.float32)
        flat = windows.reshape(-1, windows.shape[-1])
        if not self.config.deltas:
            self.set_normalisation(flat.mean(0), flat.std(0))
            return
        d = window_deltas(windows).reshape(-1, windows.shape[-1])
        self.set_normalisation(flat.mean(0), flat.std(0), d.mean(0), d.std(0))


def window_deltas(windows: jax.Array) -> jax.Array:
    """`f32[B, T-1, F]` step-to-step changes `f[k] - f[k-1]` of windows `f32[B, T, F]`."""
    return windows[:, 1:] - windows[:, :-1]


def make_model(config: ModelConfig, seed: int) -> LSTMClassifier:
    """A freshly initialised classifier (deterministic in `seed`)."""
    return LSTMClassifier(config, rngs=nnx.Rngs(params=seed))


def check_windows(windows: jax.Array, num_features: int, window_steps: int = 4) -> None:
    """Raise `ValueError` unless `windows` is `[B, window_steps, num_features]`."""
    shape = tuple(windows.shape)
    if len(shape) != 3 or shape[1] != window_steps or shape[2] != num_features:
        raise ValueError(
            f"feature windows must have shape [B, {window_steps}, {num_features}] "
            f"(batch, steps of 0.25 s, features); got {shape}"
        )
