"""How separable are 1 s style windows at all? A strong non-LSTM classifier on the same windows.

Fits scikit-learn's HistGradientBoostingClassifier on hand-made features of the style
windows of a training config's dataset (the raw window `[dx, dy, d_center] x 4`, its
first and second step-to-step differences, variances, extremes and means) and reports
test accuracy and the row-normalised confusion matrix. Its accuracy is an empirical
lower bound of the Bayes ceiling of the window task (the style label is constant per
driver, so a calm phase of an erratic driver cannot be told from a normal one in 1 s),
and a reference for the LSTM.

Usage: .venv/bin/python benchmarks/inference_separability.py [--config
configs/inference/style.yaml] [--max-train 100000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def window_features(w: np.ndarray) -> np.ndarray:
    """`f32[N, 4, 3]` style windows -> `f32[N, 39]` hand-made features."""
    dx, dy, dc = w[..., 0], w[..., 1], w[..., 2]
    ddx, ddy = np.diff(dx, axis=1), np.diff(dy, axis=1)
    dddy = np.diff(ddy, axis=1)

    def col(a):
        return a[:, None]

    parts = [
        dx,
        dy,
        dc,
        ddx,
        ddy,
        dddy,
        col(dx.var(1)),
        col(dy.var(1)),
        col(np.abs(ddy).max(1)),
        col(np.abs(ddx).max(1)),
        col(dy.mean(1)),
        col(dc.var(1)),
        col(np.abs(dx).sum(1)),
    ]
    return np.concatenate(parts, axis=1)


def main() -> None:
    from sklearn.ensemble import HistGradientBoostingClassifier

    from cidjax.inference import datasets
    from cidjax.inference.config import load_config
    from cidjax.inference.metrics import classification_report

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="configs/inference/style.yaml")
    parser.add_argument("--max-train", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    config = load_config(args.config)
    data = datasets.load_dataset(config.dataset)
    x_train, y_train = data.train.task_arrays("style")
    x_test, y_test = data.test.task_arrays("style")
    rng = np.random.default_rng(args.seed)
    n = min(args.max_train, len(x_train))
    idx = rng.choice(len(x_train), n, replace=False)
    t0 = time.perf_counter()
    model = HistGradientBoostingClassifier(
        max_iter=300, learning_rate=0.1, max_leaf_nodes=63, random_state=args.seed
    )
    model.fit(window_features(x_train[idx]), y_train[idx])
    pred = model.predict(window_features(x_test))
    rep = classification_report(y_test, pred, 4)
    cm = np.asarray(rep["confusion"], np.float64)
    print(
        f"HistGradientBoosting on {n} training windows ({time.perf_counter() - t0:.0f} s): "
        f"test accuracy {rep['accuracy']:.3f}, weighted F1 {rep['f1']:.3f} (n={rep['n']})"
    )
    print("confusion (rows = true normal, lon., lat., both; row-normalised):")
    print(np.array2string(cm / cm.sum(1, keepdims=True), precision=3, suppress_small=True))


if __name__ == "__main__":
    main()
