"""Table I and the normal-driver targets of issue 23 for the human-world classifiers.

`python -m cidjax.inference.human_report [--json FILE] [--no-tsf]` evaluates the
classifiers trained on `configs/world/human.yaml` (`weights/human/`) and the shipped ones
(`weights/`, trained on the default world) on the same test sets:

- **in-world**: the test split of each task's dataset
  (`configs/inference/{style,intent}-human.yaml`);
- **shifted** (`SHIFTED`): every range outside the training one at once: the world
  `configs/world/human-shifted.yaml` (twice the normal drivers' wander and offset), denser
  traffic (rows 22 m apart instead of 35, 12 exo drivers instead of 8), and either slow
  drivers with mild erratic manoeuvres ("shifted-low": desired 1-3 m/s, intensity
  0.5-0.8) or fast drivers with strong ones ("shifted-high": 20-28 m/s, 1.2-1.6); all of
  their episodes are test episodes, reported apart and pooled ("shifted");
- **one shift at a time** (`ONE_SHIFT`): the training spec with one of those changes.

The rule-based and TSF baselines are fitted once per task on the in-world training split
and scored on every test set (they are the same for both LSTMs). Per LSTM and test set:
Table I (accuracy, weighted precision / recall / F1), for style the Bayes filter over 2 s
(`report.filter_vs_single_window`), and the targets on the NORMAL drivers
(`normal_style_target`, `keep_target`): the share of normal vehicles whose style belief
after the filter over their last 4 s is "normal", and the share of their lane-keeping
windows called keep. Each task uses its own config's dataset (they may differ in size).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import time
from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from cidjax.inference import bayes_filter, datasets, metrics, report
from cidjax.inference import features as feat
from cidjax.inference.baselines import RuleBased, TimeSeriesForest
from cidjax.inference.checkpoints import WEIGHTS_DIR, Classifier, load_classifier
from cidjax.inference.config import DatasetSpec, load_config
from cidjax.inference.datasets import DatasetSplits, WindowSet
from cidjax.types import Intent, Style

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
HUMAN_WEIGHTS_DIR = WEIGHTS_DIR / "human"
"""The classifiers trained on the human world: `intent.npz`, `style.npz`."""

SHIFTED_WORLD = "configs/world/human-shifted.yaml"
"""Like the training configs' `dataset.world`, taken from the current folder (the
repository root)."""
SHIFTED_COMMON = {
    "world": SHIFTED_WORLD,
    "row_spacing": 22.0,
    "num_vehicles": 12,
    "num_episodes": 100,
    "seed": 1000,
}
SHIFTED = {
    "shifted-low": {**SHIFTED_COMMON, "desired_speed": (1.0, 3.0), "intensity": (0.5, 0.8)},
    "shifted-high": {**SHIFTED_COMMON, "desired_speed": (20.0, 28.0), "intensity": (1.2, 1.6)},
}
"""The shifted test sets: `dataclasses.replace` of the training spec with these (every
range shifted at once); "shifted" pools the two."""

ONE_SHIFT = {
    "only-wander-x2": {"world": SHIFTED_WORLD},
    "only-dense": {"row_spacing": 22.0, "num_vehicles": 12},
    "only-slow": {"desired_speed": (1.0, 3.0)},
    "only-fast": {"desired_speed": (20.0, 28.0)},
    "only-mild": {"intensity": (0.5, 0.8)},
    "only-strong": {"intensity": (1.2, 1.6)},
}
"""One shift at a time (the training spec otherwise; 60 episodes each, seed 2000): which
shift costs what."""
ONE_SHIFT_COMMON = {"num_episodes": 60, "seed": 2000}


NORMAL_HISTORY_S = 4.0
"""s of history of the normal-driver target: poses t-16..t (13 windows of 1 s)."""


def shifted_spec(train: DatasetSpec, which: str) -> DatasetSpec:
    """The test spec `which` (a key of `SHIFTED` or `ONE_SHIFT`) of the training spec."""
    if which in SHIFTED:
        return dataclasses.replace(train, **SHIFTED[which])
    return dataclasses.replace(train, **ONE_SHIFT_COMMON, **ONE_SHIFT[which])


def pooled(*sets: WindowSet) -> WindowSet:
    """Windows of several splits in one set (episode indices stay distinct only within one
    dataset: pool splits of one dataset, or offset the episodes, as `pooled_datasets`)."""
    fields = [f.name for f in dataclasses.fields(WindowSet)]
    return WindowSet(**{f: np.concatenate([getattr(s, f) for s in sets]) for f in fields})


def all_windows(data: DatasetSplits) -> WindowSet:
    """Every split of a test-only dataset as one set."""
    return pooled(data.train, data.val, data.test)


def pooled_datasets(sets: list[WindowSet]) -> WindowSet:
    """Windows of different datasets, with their episode indices made distinct."""
    out, offset = [], 0
    for s in sets:
        out.append(dataclasses.replace(s, episode=s.episode + offset))
        offset += int(s.episode.max()) + 1 if len(s) else 0
    return pooled(*out)


def _as_test(train: WindowSet, test: WindowSet) -> DatasetSplits:
    return DatasetSplits(train=train, val=train, test=test)


def settling_keep(ws: WindowSet) -> np.ndarray:
    """`bool[N]` LANE_KEEP windows within `datasets.SETTLE_STEPS` after a window of the
    same track that was not LANE_KEEP (a lane change just ended: its label is keep while
    the car still moves sideways; left out of the keep share, as the intent data do)."""
    key = {}
    for i, (e, v, t) in enumerate(zip(ws.episode, ws.vehicle, ws.t_end, strict=True)):
        key[(int(e), int(v), int(t))] = i
    out = np.zeros(len(ws), bool)
    changing = ws.intent != Intent.LANE_KEEP
    for i in np.flatnonzero(~changing):
        e, v, t = int(ws.episode[i]), int(ws.vehicle[i]), int(ws.t_end[i])
        for k in range(1, datasets.SETTLE_STEPS + 1):
            j = key.get((e, v, t - k))
            if j is not None and changing[j]:
                out[i] = True
                break
    return out


def normal_style_target(style: Classifier, ws: WindowSet) -> dict:
    """The share of the NORMAL vehicles of `ws` whose style belief is "normal" after the
    Bayes filter (the classifier's prior and forgetting) over their last 4 s of windows
    (`normal_vehicles_normal_after_4s`, per vehicle with at least 4 s of consecutive
    windows); `normal_chains_normal_after_4s`: the same over every 4 s run of windows."""
    x_style = ws.windows[..., list(feat.STYLE_FROM_INTENT)]
    probs = report.lstm_probs(style, x_style)
    count = report.windows_in_history(NORMAL_HISTORY_S, style.window_steps)
    chains = report._chains(ws.episode, ws.vehicle, ws.t_end, count)
    chains = chains[ws.style[chains[:, -1]] == Style.NORMAL]
    update = bayes_filter.update_filter
    state = bayes_filter.init_filter(style.prior, len(chains))
    on = jnp.ones((len(chains),), bool)
    for k in range(count):
        p = jnp.asarray(probs[chains[:, k]])
        state = update(state, p, style.prior, on, on, style.forgetting)
    called = np.asarray(bayes_filter.belief(state)).argmax(-1) == Style.NORMAL
    last = chains[:, -1]
    track = ws.episode[last].astype(np.int64) * 10_000 + ws.vehicle[last]
    latest = {}
    for i, (tr, t) in enumerate(zip(track, ws.t_end[last], strict=True)):
        if tr not in latest or t > ws.t_end[last][latest[tr]]:
            latest[tr] = i
    per_vehicle = called[list(latest.values())]
    return {
        "normal_vehicles": len(per_vehicle),
        "normal_vehicles_normal_after_4s": float(per_vehicle.mean()),
        "normal_chains": len(chains),
        "normal_chains_normal_after_4s": float(called.mean()),
    }


def keep_target(intent: Classifier, ws: WindowSet) -> dict:
    """The share of the NORMAL drivers' lane-keeping windows of `ws` (without the
    `settling_keep` ones) the intent LSTM calls keep (`keep_windows_called_keep`);
    `..._all_drivers` over every driver's."""
    pred = report.lstm_probs(intent, ws.windows).argmax(-1)
    keep = (ws.intent == Intent.LANE_KEEP) & ~settling_keep(ws)
    normal = ws.style == Style.NORMAL
    return {
        "normal_keep_windows": int((keep & normal).sum()),
        "keep_windows_called_keep": float(np.mean(pred[keep & normal] == Intent.LANE_KEEP)),
        "keep_windows_all_drivers": int(keep.sum()),
        "keep_windows_called_keep_all_drivers": float(np.mean(pred[keep] == Intent.LANE_KEEP)),
    }


def test_sets(
    spec: DatasetSpec,
    data: DatasetSplits,
    test_only: Callable[[DatasetSpec], WindowSet],
    one_shift: bool,
) -> dict:
    """`{name: WindowSet}`: the test split of `data` (the dataset of `spec`) as
    "in-world", the `SHIFTED` sets apart and pooled, and, with `one_shift`, `ONE_SHIFT`;
    `test_only(spec)` gives every window of a test-only dataset."""
    shifted = {w: test_only(shifted_spec(spec, w)) for w in SHIFTED}
    tests = {"in-world": data.test, **shifted}
    tests["shifted"] = pooled_datasets(list(shifted.values()))
    if one_shift:
        for w in ONE_SHIFT:
            tests[w] = test_only(shifted_spec(spec, w))
    return tests


def evaluate(
    *,
    tsf: bool = True,
    tsf_trees: int = 500,
    tsf_max_train: int = 5000,
    cache_dir=None,
    progress=print,
    one_shift: bool = True,
) -> dict:
    """All figures (see the module docstring) as a nested dict.

    Each task is trained and scored on its own config's dataset: the in-world test set of
    a task is the test split of its dataset, and the shifted sets are derived from its
    spec (`shifted_spec` sets `num_episodes` and `seed`, so two specs that differ only in
    their size give the same shifted sets). The style target on the normal drivers is
    taken on the style test sets, the keep target on the intent ones."""
    tasks = ("style", "intent")
    cfg = {t: load_config(CONFIG_DIR / "inference" / f"{t}-human.yaml") for t in tasks}
    spec = {t: cfg[t].dataset for t in tasks}
    t0 = time.perf_counter()
    data = {t: datasets.load_dataset(spec[t], cache_dir) for t in tasks}

    @functools.cache
    def test_only(s: DatasetSpec) -> WindowSet:  # the tasks' shifted sets are loaded once
        return all_windows(datasets.load_dataset(s, cache_dir))

    tests = {t: test_sets(spec[t], data[t], test_only, one_shift) for t in tasks}
    progress(f"datasets ready ({time.perf_counter() - t0:.0f} s)")
    lstms = {
        "human": {t: load_classifier(HUMAN_WEIGHTS_DIR / f"{t}.npz") for t in tasks},
        "shipped": {t: load_classifier(WEIGHTS_DIR / f"{t}.npz") for t in tasks},
    }
    out = {
        "training_specs": {t: dataclasses.asdict(spec[t]) for t in tasks},
        "test_specs": {
            t: {
                w: dataclasses.asdict(shifted_spec(spec[t], w))
                for w in [*SHIFTED, *(ONE_SHIFT if one_shift else ())]
            }
            for t in tasks
        },
        "tables": {},
        "bayes_filter_2s": {},
        "targets": {},
    }
    for task in tasks:
        x_train, y_train = data[task].train.task_arrays(task)
        baselines = {"rule_based": RuleBased(task).fit(x_train, y_train)}
        if tsf:
            t1 = time.perf_counter()
            model = TimeSeriesForest(n_estimators=tsf_trees, seed=0, max_train=tsf_max_train)
            baselines["tsf"] = model.fit(x_train, y_train)
            progress(f"{task}: TSF fitted ({time.perf_counter() - t1:.0f} s)")
        n_cls = len(report.class_names(task))
        for test_name, ws in tests[task].items():
            x, y = ws.task_arrays(task)
            rows = {}
            for name, b in baselines.items():
                rows[name] = metrics.classification_report(y, b.predict(x), n_cls)
            for who, clf in lstms.items():
                pred = report.lstm_probs(clf[task], x).argmax(-1)
                rows[f"lstm_{who}"] = metrics.classification_report(y, pred, n_cls)
            out["tables"][f"{task}/{test_name}"] = rows
            progress(f"{task} / {test_name} (n = {len(y)}):\n{format_rows(rows)}")
    for test_name in tests["style"]:
        ws_style, ws_intent = tests["style"][test_name], tests["intent"][test_name]
        for who, clf in lstms.items():
            splits = _as_test(data["style"].train, ws_style)
            g = report.filter_vs_single_window(clf["style"], splits)
            out["bayes_filter_2s"][f"{who}/{test_name}"] = g
            t = {
                **normal_style_target(clf["style"], ws_style),
                **keep_target(clf["intent"], ws_intent),
            }
            out["targets"][f"{who}/{test_name}"] = t
            progress(
                f"{who} / {test_name}: filter 2 s {g['filter_accuracy']:.3f} (single "
                f"{g['single_window_accuracy']:.3f}, n = {g['n']}); normal after 4 s "
                f"{t['normal_vehicles_normal_after_4s']:.3f} of {t['normal_vehicles']}; "
                f"keep called keep {t['keep_windows_called_keep']:.3f} of "
                f"{t['normal_keep_windows']}"
            )
    return out


LABELS = {
    "rule_based": "Rule-based",
    "tsf": "TSF",
    "lstm_human": "LSTM (human)",
    "lstm_shipped": "LSTM (shipped)",
}


def format_rows(rows: dict) -> str:
    lines = [f"{'Algorithm':<16}{'Accuracy':>10}{'Precision':>11}{'Recall':>9}{'F1 Score':>10}"]
    for m, r in rows.items():
        lines.append(
            f"{LABELS.get(m, m):<16}{r['accuracy']:>10.3f}{r['precision']:>11.3f}"
            f"{r['recall']:>9.3f}{r['f1']:>10.3f}"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    from cidjax.io import atomic_write_json

    parser = argparse.ArgumentParser(prog="python -m cidjax.inference.human_report")
    parser.add_argument("--json", default=None, help="write all figures to this file")
    parser.add_argument("--no-tsf", action="store_true", help="skip the (slow) TSF baseline")
    parser.add_argument("--tsf-trees", type=int, default=500)
    parser.add_argument("--tsf-max-train", type=int, default=5000)
    parser.add_argument("--cache-dir", default=None, help="dataset cache folder")
    parser.add_argument(
        "--no-one-shift", action="store_true", help="skip the one-shift-at-a-time test sets"
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    result = evaluate(
        tsf=not args.no_tsf,
        tsf_trees=args.tsf_trees,
        tsf_max_train=args.tsf_max_train,
        cache_dir=args.cache_dir,
        one_shift=not args.no_one_shift,
    )
    result["seconds"] = time.perf_counter() - t0
    if args.json:
        atomic_write_json(args.json, result, sort_keys=False)
        print(f"wrote {args.json} ({result['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
