"""The online inference step of the planner loop: features -> both LSTMs -> Bayes filter.

Every 0.25 s `cidjax.planning.Agent` calls `online_step` with the last
`Classifiers.history_poses` poses of every vehicle (5 for the paper's 1 s windows); each
classifier reads the last W + 1 of them (its own `window_steps` W). It returns the
per-vehicle beliefs that `PlannerInputs` carries. Unbatched over
episodes (vmap it for a batch), batched over vehicles; `online_step_jit` is the jitted
version (the classifiers are a pytree argument, so the weights are not baked in).
"""

from __future__ import annotations

from pathlib import Path

import flax.struct
import jax
import jax.numpy as jnp

from cidjax.inference import bayes_filter, features
from cidjax.inference.checkpoints import WEIGHTS_DIR, Classifier, load_classifier


@flax.struct.dataclass
class Classifiers:
    """The two trained classifiers the planner uses (a pytree)."""

    intent: Classifier
    style: Classifier

    @property
    def history_poses(self) -> int:
        """Poses both classifiers need: the longer window plus one (5 for 1 s windows)."""
        return max(self.intent.window_steps, self.style.window_steps) + 1


def load_classifiers(intent_path: str | Path, style_path: str | Path) -> Classifiers:
    """Classifiers from two `classifier.npz` files (or training workdirs)."""
    intent = load_classifier(intent_path)
    style = load_classifier(style_path)
    if intent.task != "intent" or style.task != "style":
        raise ValueError(
            f"expected an intent and a style classifier; got tasks {intent.task!r} "
            f"({intent_path}) and {style.task!r} ({style_path})"
        )
    return Classifiers(intent=intent, style=style)


def load_default_classifiers() -> Classifiers:
    """The shipped classifiers (`cidjax/inference/weights/{intent,style}.npz`)."""
    return load_classifiers(WEIGHTS_DIR / "intent.npz", WEIGHTS_DIR / "style.npz")


def init_filter_state(classifiers: Classifiers, num_vehicles: int) -> bayes_filter.FilterState:
    """Every vehicle's style belief at the style classifier's prior."""
    return bayes_filter.init_filter(classifiers.style.prior, num_vehicles)


def online_step(
    classifiers: Classifiers,
    filter_state: bayes_filter.FilterState,
    history_x: jax.Array,
    history_y: jax.Array,
    history_valid: jax.Array,
    road,
) -> tuple[bayes_filter.FilterState, jax.Array, jax.Array]:
    """One 0.25 s inference step for all V vehicles (unbatched over episodes).

    Args:
      classifiers: intent and style classifiers.
      filter_state: style filter state `[V, 4]`.
      history_x: `f32[P, V]` longitudinal positions (m), oldest first, last row = now;
        P >= `classifiers.history_poses` (5 for the paper's windows).
      history_y: `f32[P, V]` lateral positions (m), likewise.
      history_valid: `bool[P, V]`.
      road: the road context.

    Returns:
      `(filter_state, intent_probs f32[V, 3], style_probs f32[V, 4])`. A vehicle without
      a classifier's W + 1 valid poses gets the intent classifier's prior, or keeps its
      style belief (a vehicle absent now is reset to the style prior).
    """
    if history_x.shape[0] < classifiers.history_poses:
        raise ValueError(
            f"history_x has {history_x.shape[0]} poses; the classifiers' windows "
            f"({classifiers.intent.window_steps} and {classifiers.style.window_steps} steps) "
            f"need {classifiers.history_poses}"
        )

    def window(classifier: Classifier, column: int):
        """(`window_features`' output `column`: 0 intent, 1 style; valid) on the last
        W + 1 poses of `classifier`'s window."""
        poses = classifier.window_steps + 1
        w = features.window_features(
            road,
            history_x[-poses:],
            history_y[-poses:],
            history_valid[-poses:],
            classifier.window_steps,
        )
        return w[column], w[2]

    intent_w, intent_full = window(classifiers.intent, 0)
    style_w, full = window(classifiers.style, 1)
    intent_p = classifiers.intent.probs(intent_w)
    style_p = classifiers.style.probs(style_w)
    present = history_valid[-1]
    filter_state = bayes_filter.update_filter(
        filter_state,
        style_p,
        classifiers.style.prior,
        update=full,
        present=present,
        forgetting=classifiers.style.forgetting,
    )
    intent_p = jnp.where(intent_full[:, None], intent_p, classifiers.intent.prior)
    return filter_state, intent_p, bayes_filter.belief(filter_state)


online_step_jit = jax.jit(online_step)
