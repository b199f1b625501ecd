"""Paper Table I on the held-out test set, confusion matrices, and the Bayes-filter gain.

`classification_table(task, ...)` evaluates the LSTM, the rule-based baseline and TSF on
the same test windows (baselines fitted on the training split of the same dataset).
`filter_vs_single_window(...)` compares, on every test track position with 2 s of
history (poses t-8..t: for the paper's 1 s windows, the 5 consecutive windows ending at
t, t-1, ..., t-4), the Bayes filter's style belief at t with the single window at t,
both against the label at t. A classifier of W-step windows fits 9 - W windows into the
same 2 s (one for W = 8), so classifiers of any window are compared on equal history.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.inference import bayes_filter, metrics
from cidjax.inference.baselines import RuleBased, TimeSeriesForest
from cidjax.inference.checkpoints import Classifier
from cidjax.inference.datasets import DatasetSplits
from cidjax.inference.features import last_steps
from cidjax.io import atomic_path
from cidjax.types import STEP_SECONDS, Intent, Style

FILTER_HISTORY_S = 2.0
"""s of observed history the Bayes filter of Table I aggregates (poses t-8..t)."""


def windows_in_history(history_s: float, window_steps: int) -> int:
    """Consecutive windows of `window_steps` steps whose poses fit into `history_s`
    seconds (5 windows of 4 steps in 2 s); at least 1, so a window longer than
    `history_s` is one window over its own length (`filter_vs_single_window` reports
    the history it used)."""
    return max(1, int(round(history_s / STEP_SECONDS)) - window_steps + 1)


def class_names(task: str) -> list[str]:
    enum = Intent if task == "intent" else Style
    return [m.name.lower() for m in enum]


def lstm_probs(classifier: Classifier, windows: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """Classifier probabilities `f32[N, C]` of windows `[N, W', F]` (jitted, in chunks);
    windows longer than the classifier's W are cut to their last W steps
    (`features.last_steps`)."""
    windows = last_steps(windows, classifier.window_steps)
    fn = jax.jit(lambda c, w: c.probs(w))
    out = [
        np.asarray(fn(classifier, jnp.asarray(windows[i : i + chunk])))
        for i in range(0, len(windows), chunk)
    ]
    return np.concatenate(out) if out else np.zeros((0, classifier.prior.shape[0]), np.float32)


def classification_table(
    task: str,
    classifier: Classifier,
    data: DatasetSplits,
    *,
    tsf: bool = True,
    tsf_max_train: int = 5000,
    tsf_trees: int = 500,
    seed: int = 0,
) -> dict:
    """`{method: classification_report}` for "lstm", "rule_based" and (optionally) "tsf"."""
    if classifier.task != task:
        raise ValueError(f"the classifier is a {classifier.task!r} model, not {task!r}")
    x_train, y_train = data.train.task_arrays(task)
    x_test, y_test = data.test.task_arrays(task)
    num_classes = len(class_names(task))
    preds = {"lstm": lstm_probs(classifier, x_test).argmax(-1)}
    preds["rule_based"] = RuleBased(task).fit(x_train, y_train).predict(x_test)
    if tsf:
        model = TimeSeriesForest(n_estimators=tsf_trees, seed=seed, max_train=tsf_max_train)
        preds["tsf"] = model.fit(x_train, y_train).predict(x_test)
    return {m: metrics.classification_report(y_test, p, num_classes) for m, p in preds.items()}


def _chains(episode, vehicle, t_end, length: int) -> np.ndarray:
    """`int[M, length]` indices of runs of consecutive windows of one track (oldest first)."""
    order = np.lexsort((t_end, vehicle, episode))
    e, v, t = episode[order], vehicle[order], t_end[order]
    follows = np.zeros(len(order), bool)
    follows[1:] = (e[1:] == e[:-1]) & (v[1:] == v[:-1]) & (t[1:] == t[:-1] + 1)
    run = np.zeros(len(order), np.int64)
    for i in range(1, len(order)):
        run[i] = run[i - 1] + 1 if follows[i] else 0
    ends = np.flatnonzero(run >= length - 1)
    return order[ends[:, None] - np.arange(length - 1, -1, -1)[None, :]]


def filter_vs_single_window(
    classifier: Classifier, data: DatasetSplits, forgetting: float | None = None
) -> dict:
    """Style accuracy of the Bayes filter over 2 s of history vs a single window (test
    set). In the result, `windows`: how many windows the filter aggregated; `history_s`
    and `window_s`: the seconds they and one window span (2 s and 1 s for the paper's
    windows; a window longer than 2 s spans more)."""
    test = data.test
    x, y = test.task_arrays("style")
    count = windows_in_history(FILTER_HISTORY_S, classifier.window_steps)
    chains = _chains(test.episode, test.vehicle, test.t_end, count)
    if len(chains) == 0:
        raise ValueError("the test split has no track with 2 s of consecutive windows")
    probs = lstm_probs(classifier, x)
    lam = float(classifier.forgetting if forgetting is None else forgetting)
    update = jax.jit(bayes_filter.update_filter)
    state = bayes_filter.init_filter(classifier.prior, len(chains))
    on = jnp.ones((len(chains),), bool)
    for k in range(count):
        state = update(state, jnp.asarray(probs[chains[:, k]]), classifier.prior, on, on, lam)
    filtered = np.asarray(bayes_filter.belief(state)).argmax(-1)
    last = chains[:, -1]
    labels = y[last]
    single = probs[last].argmax(-1)
    return {
        "n": int(len(chains)),
        "windows": count,
        "history_s": (count + classifier.window_steps - 1) * STEP_SECONDS,
        "window_s": classifier.window_steps * STEP_SECONDS,
        "forgetting": lam,
        "single_window_accuracy": float(np.mean(single == labels)),
        "filter_accuracy": float(np.mean(filtered == labels)),
        "single_window_f1": metrics.classification_report(labels, single, 4)["f1"],
        "filter_f1": metrics.classification_report(labels, filtered, 4)["f1"],
    }


def plot_confusion(report: dict, names: list[str], title: str, path: str | Path) -> None:
    """Row-normalised confusion matrix as a PNG (written atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = np.asarray(report["confusion"], np.float64)
    norm = cm / np.maximum(cm.sum(1, keepdims=True), 1)
    fig, ax = plt.subplots(figsize=(4.8, 4.2))
    ax.imshow(norm, cmap="Blues", vmin=0, vmax=1)
    for i in range(cm.shape[0]):
        for j in range(cm.shape[1]):
            color = "white" if norm[i, j] > 0.5 else "black"
            ax.text(
                j,
                i,
                f"{norm[i, j]:.2f}\n({int(cm[i, j])})",
                ha="center",
                va="center",
                fontsize=8,
                color=color,
            )
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"{title}\nacc {report['accuracy']:.3f}  F1 {report['f1']:.3f}", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)


def format_table(table: dict) -> str:
    """Table I layout: Algorithm, Accuracy, Precision, Recall, F1 (weighted)."""
    label = {"rule_based": "Rule-based", "tsf": "TSF", "lstm": "LSTM network"}
    lines = [f"{'Algorithm':<14}{'Accuracy':>10}{'Precision':>11}{'Recall':>9}{'F1 Score':>10}"]
    for method in ("rule_based", "tsf", "lstm"):
        if method in table:
            r = table[method]
            lines.append(
                f"{label[method]:<14}{r['accuracy']:>10.3f}{r['precision']:>11.3f}"
                f"{r['recall']:>9.3f}{r['f1']:>10.3f}"
            )
    return "\n".join(lines)
