"""Intent and driving style of recorded trajectories: the shipped (or your) classifiers on
the windows of an NGSIM file (1 s, or the classifiers' own length), and each vehicle's
style through the Bayes filter of eq. 1 over its windows in time order, as the planner
would see it.

`classify_trajectories(path)` returns a `TrajectoryBeliefs`; `write_beliefs` writes it as
`windows.csv`, `vehicles.csv`, `beliefs.json` and `beliefs.png`
(`cidjax classify FILE` does both).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.errors import UserError
from cidjax.inference import bayes_filter
from cidjax.inference import features as feat
from cidjax.inference.ngsim import NgsimWindows, load_ngsim
from cidjax.inference.online import Classifiers
from cidjax.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from cidjax.types import Intent, Style

INTENT_NAMES = tuple(m.name.lower() for m in Intent)
STYLE_NAMES = tuple(m.name.lower() for m in Style)


@dataclasses.dataclass(frozen=True)
class TrajectoryBeliefs:
    """Classifier outputs for every window of a file (N windows, M tracks).

    Attributes:
      windows: the loader's `NgsimWindows` (features, labels, vehicle, lane, frame).
      intent_probs: `f32[N, 3]` P(keep, left, right) of each window.
      style_probs: `f32[N, 4]` the style LSTM on each window alone.
      filtered_style: `f32[N, 4]` the vehicle's Bayes-filtered style after that window
        (the filter runs over the vehicle's windows in time order).
      track: `int32[N]` index of the window's (location, vehicle) track in `tracks`.
      tracks: the M `(location, vehicle_id)` pairs, in file order.
    """

    windows: NgsimWindows
    intent_probs: np.ndarray
    style_probs: np.ndarray
    filtered_style: np.ndarray
    track: np.ndarray
    tracks: tuple[tuple[str, int], ...]

    def _by_track(self) -> list[np.ndarray]:
        """Per track, its window indices in time order (one sort for all tracks)."""
        order = np.lexsort((self.windows.t_end_s, self.track))
        starts = np.flatnonzero(np.diff(self.track[order])) + 1
        return np.split(order, starts)

    def final_styles(self) -> np.ndarray:
        """`f32[M, 4]` each track's filtered style after its last window."""
        return self.filtered_style[[mine[-1] for mine in self._by_track()]]

    def vehicle_rows(self) -> list[dict[str, Any]]:
        """One summary per track: windows, final filtered style, shares of predictions."""
        rows = []
        intent_pred = self.intent_probs.argmax(-1)
        t = self.windows.t_end_s
        for (location, vehicle), mine in zip(self.tracks, self._by_track(), strict=True):
            final = self.filtered_style[mine[-1]]
            keep = self.windows.intent[mine] == Intent.LANE_KEEP
            rows.append(
                {
                    "location": location,
                    "vehicle_id": vehicle,
                    "windows": int(mine.size),
                    "first_s": float(t[mine[0]]),
                    "last_s": float(t[mine[-1]]),
                    "final_style": STYLE_NAMES[int(final.argmax())],
                    **{f"p_{n}": float(p) for n, p in zip(STYLE_NAMES, final, strict=True)},
                    "keep_windows": int(keep.sum()),
                    "keep_called_keep": (
                        float(np.mean(intent_pred[mine][keep] == Intent.LANE_KEEP))
                        if keep.any()
                        else None
                    ),
                }
            )
        return rows

    def summary(self) -> dict[str, Any]:
        """Headline figures: windows, tracks, intent accuracy against the lane-change
        labels, the share of lane-keeping windows called keep, final styles per track."""
        w = self.windows
        pred = self.intent_probs.argmax(-1)
        keep = w.intent == Intent.LANE_KEEP
        finals = self.final_styles().argmax(-1)
        return {
            "windows": int(len(w.intent)),
            "tracks": len(self.tracks),
            "gaps": w.gaps,
            "lane_flickers_removed": w.flickers,
            "intent_accuracy": float(np.mean(pred == w.intent)),
            "keep_windows_called_keep": float(np.mean(pred[keep] == Intent.LANE_KEEP))
            if keep.any()
            else None,
            "window_style_counts": {
                n: int(np.sum(self.style_probs.argmax(-1) == k)) for k, n in enumerate(STYLE_NAMES)
            },
            "final_style_counts": {n: int(np.sum(finals == k)) for k, n in enumerate(STYLE_NAMES)},
        }


def _tracks(windows: NgsimWindows) -> tuple[np.ndarray, tuple[tuple[str, int], ...]]:
    keys = list(zip(windows.location.tolist(), windows.vehicle_id.tolist(), strict=True))
    order = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    return np.asarray([order[k] for k in keys], np.int32), tuple(order)


@jax.jit
def _filter_tracks(classifier: Any, probs: jax.Array, valid: jax.Array) -> jax.Array:
    """Bayes-filtered beliefs `f32[T, M, C]` of M tracks from per-step `probs [T, M, C]`
    (`valid [T, M]`: the track has a window at step t)."""
    state = bayes_filter.init_filter(classifier.prior, probs.shape[1])

    def step(state, inputs):
        p, v = inputs
        state = bayes_filter.update_filter(
            state, p, classifier.prior, v, jnp.ones_like(v), classifier.forgetting
        )
        return state, bayes_filter.belief(state)

    _, beliefs = jax.lax.scan(step, state, (probs, valid))
    return beliefs


def filter_styles(
    classifier: Any, style_probs: np.ndarray, track: np.ndarray, t_end_s: np.ndarray
) -> np.ndarray:
    """Each window's filtered style `f32[N, C]`: the filter of its track after that window.

    Windows of a track are taken in time order (`t_end_s`, 0.25 s apart within a
    segment); the filter state carries across a gap.
    """
    n = len(track)
    order = np.lexsort((t_end_s, track))
    rank = np.empty(n, np.int64)
    starts = np.r_[0, np.flatnonzero(np.diff(track[order])) + 1]
    counts = np.diff(np.r_[starts, n])
    rank[order] = np.arange(n) - np.repeat(starts, counts)
    num_tracks = int(track.max()) + 1 if n else 0
    steps = int(rank.max()) + 1 if n else 0
    probs = np.full((steps, num_tracks, style_probs.shape[1]), 1.0, np.float32)
    valid = np.zeros((steps, num_tracks), bool)
    probs[rank, track] = style_probs
    valid[rank, track] = True
    beliefs = np.asarray(_filter_tracks(classifier, jnp.asarray(probs), jnp.asarray(valid)))
    return beliefs[rank, track]


def classify_windows(
    windows: NgsimWindows, classifiers: Classifiers | None = None
) -> TrajectoryBeliefs:
    """Intent and style beliefs of every window, and each track's filtered style
    (`classifiers`: default the shipped weights). A classifier of a shorter window than
    the loaded one reads the last steps of each window."""
    from cidjax.inference.online import load_default_classifiers
    from cidjax.inference.report import lstm_probs

    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    have = windows.windows.shape[1]
    if have < classifiers.history_poses - 1:
        raise UserError(
            f"the windows have {have} steps; the classifiers need "
            f"{classifiers.history_poses - 1} (load_ngsim(..., window_steps="
            f"{classifiers.history_poses - 1}))"
        )
    intent_probs = lstm_probs(classifiers.intent, windows.windows)
    style_probs = lstm_probs(classifiers.style, windows.windows[..., list(feat.STYLE_FROM_INTENT)])
    track, tracks = _tracks(windows)
    filtered = filter_styles(classifiers.style, style_probs, track, windows.t_end_s)
    return TrajectoryBeliefs(windows, intent_probs, style_probs, filtered, track, tracks)


def classify_trajectories(
    path: str | Path,
    classifiers: Classifiers | None = None,
    *,
    units: str = "ft",
    lane_width: float | None = None,
) -> TrajectoryBeliefs:
    """`load_ngsim(path, units=..., lane_width=...)` at the classifiers' window, then
    `classify_windows`."""
    from cidjax.inference.online import load_default_classifiers

    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    windows = load_ngsim(
        path, units=units, lane_width=lane_width, window_steps=classifiers.history_poses - 1
    )
    return classify_windows(windows, classifiers)


def _csv(rows: list[dict[str, Any]]) -> str:
    buffer = io.StringIO()
    if rows:
        writer = csv.DictWriter(buffer, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return buffer.getvalue()


def window_rows(beliefs: TrajectoryBeliefs) -> list[dict[str, Any]]:
    """One row per window: where and when, its label, and the three beliefs."""
    w = beliefs.windows
    rows = []
    for i in range(len(w.intent)):
        rows.append(
            {
                "location": w.location[i],
                "vehicle_id": int(w.vehicle_id[i]),
                "t_end_s": round(float(w.t_end_s[i]), 3),
                "frame_id": int(w.frame_id[i]),
                "lane_id": int(w.lane_id[i]),
                "intent_label": INTENT_NAMES[int(w.intent[i])],
                "intent": INTENT_NAMES[int(beliefs.intent_probs[i].argmax())],
                **{
                    f"p_{n}": round(float(p), 5)
                    for n, p in zip(INTENT_NAMES, beliefs.intent_probs[i], strict=True)
                },
                "style": STYLE_NAMES[int(beliefs.style_probs[i].argmax())],
                "filtered_style": STYLE_NAMES[int(beliefs.filtered_style[i].argmax())],
                **{
                    f"filtered_p_{n}": round(float(p), 5)
                    for n, p in zip(STYLE_NAMES, beliefs.filtered_style[i], strict=True)
                },
            }
        )
    return rows


def plot_beliefs_png(beliefs: TrajectoryBeliefs, max_vehicles: int = 12) -> bytes:
    """Each track's filtered style belief over time (the first `max_vehicles` tracks, one
    panel each), with its lane-change windows shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = list(range(min(max_vehicles, len(beliefs.tracks))))
    cols = min(3, len(shown))
    rows = -(-len(shown) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.2 * cols, 2.4 * rows), squeeze=False, sharey=True
    )
    w = beliefs.windows
    for ax in axes.flat[len(shown) :]:
        ax.axis("off")
    for ax, m in zip(axes.flat, shown, strict=False):
        mine = np.flatnonzero(beliefs.track == m)
        mine = mine[np.argsort(w.t_end_s[mine])]
        t = w.t_end_s[mine]
        for k, name in enumerate(STYLE_NAMES):
            ax.plot(t, beliefs.filtered_style[mine, k], label=name, lw=1.4)
        change = w.intent[mine] != Intent.LANE_KEEP
        for ti in t[change]:
            ax.axvspan(ti - 0.125, ti + 0.125, color="0.85", lw=0)
        location, vehicle = beliefs.tracks[m]
        ax.set_title(f"{location + ' ' if location else ''}vehicle {vehicle}", fontsize=9)
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("time (s)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("filtered style", fontsize=8)
    axes[0, -1].legend(fontsize=7, loc="upper right")
    fig.suptitle("style beliefs over time (grey: lane-change windows)", fontsize=10)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    plt.close(fig)
    return buffer.getvalue()


def write_beliefs(
    beliefs: TrajectoryBeliefs, out_dir: str | Path, max_plot_vehicles: int = 12
) -> dict[str, Path]:
    """Write `windows.csv`, `vehicles.csv`, `beliefs.json` (summary, vehicles, windows)
    and `beliefs.png` (the first `max_plot_vehicles` tracks) into `out_dir` (each
    atomically); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    windows = window_rows(beliefs)
    vehicles = beliefs.vehicle_rows()
    paths = {
        "windows_csv": out / "windows.csv",
        "vehicles_csv": out / "vehicles.csv",
        "json": out / "beliefs.json",
        "plot": out / "beliefs.png",
    }
    atomic_write_text(paths["windows_csv"], _csv(windows))
    atomic_write_text(paths["vehicles_csv"], _csv(vehicles))
    atomic_write_json(
        paths["json"], {"summary": beliefs.summary(), "vehicles": vehicles, "windows": windows}
    )
    atomic_write_bytes(paths["plot"], plot_beliefs_png(beliefs, max_plot_vehicles))
    return paths
