"""Pool the episodes of several evaluation runs (other seeds, other planner groups) into one
table: how a 100-episode table is built from runs made at different times or on different
machines.

Runs pool when their configuration agrees (suite, world, classifier weights, version, and
the settings of every planner they share); they may differ in seed, episode count and
planners. Episodes are keyed by `(seed, episode)`. A key that two runs both hold must have
the same outcome in both (the runs are deterministic; only the measured latency may
differ), and every pooled planner must cover the same keys, so that all planners are
compared on the same episodes, as in a single run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cidjax.evaluation.metrics import summarize_by_scenario, summarize_planner
from cidjax.evaluation.report import write_report
from cidjax.evaluation.store import (
    EPISODES_FILE,
    PLANNER_SETTINGS_KEY,
    RESUMABLE_KEYS,
    RUN_FILE,
    check_same_configuration,
    episode_result,
    read_episode_records,
)
from cidjax.io import atomic_write_json

POOL_FILE = "pool.json"
"""Written into the pooled folder: the source runs and their seeds."""


def _load_run(run_dir: Path) -> tuple[dict[str, Any], dict[tuple[str, int], dict[str, Any]]]:
    run_path, episodes_path = run_dir / RUN_FILE, run_dir / EPISODES_FILE
    if not run_path.is_file() or not episodes_path.is_file():
        raise FileNotFoundError(
            f"{run_dir} is not an evaluation folder: it needs {RUN_FILE} and {EPISODES_FILE} "
            "(written by `cidjax evaluate --out`)"
        )
    return json.loads(run_path.read_text()), read_episode_records(episodes_path)


def _restricted(
    fingerprint: dict[str, Any], records: dict[tuple[str, int], dict[str, Any]], keep: set[str]
) -> tuple[dict[str, Any], dict[tuple[str, int], dict[str, Any]]]:
    """A run's fingerprint and records with only the planners in `keep`."""
    settings = fingerprint.get(PLANNER_SETTINGS_KEY, {})
    fingerprint = {
        **fingerprint,
        PLANNER_SETTINGS_KEY: {p: settings[p] for p in settings if p in keep},
    }
    return fingerprint, {key: r for key, r in records.items() if key[0] in keep}


def paired_travel_times(
    records: dict[tuple[str, int, int], dict[str, Any]],
    keys: Sequence[tuple[int, int]],
    planners: Sequence[str],
    reference: str,
) -> dict[str, dict[str, Any]]:
    """Travel times on the episodes that both `reference` and each other planner finished
    successfully: the table's means are over each planner's own successes, so a planner
    that crashes in the hard episodes drops them from its mean; this compares like with
    like. Per planner: `episodes` (both succeeded), both means (s) and `ratio`
    (reference / planner)."""
    paired = {}
    for name in planners:
        if name == reference:
            continue
        both = [
            (records[(reference, s, e)]["travel_time_s"], records[(name, s, e)]["travel_time_s"])
            for s, e in keys
            if records[(reference, s, e)]["outcome"] == "success"
            and records[(name, s, e)]["outcome"] == "success"
        ]
        ref_mean = sum(r for r, _ in both) / len(both) if both else None
        own_mean = sum(o for _, o in both) / len(both) if both else None
        paired[name] = {
            "episodes": len(both),
            f"{reference}_travel_time_mean_s": ref_mean,
            "travel_time_mean_s": own_mean,
            "ratio": ref_mean / own_mean if both else None,
        }
    return paired


def pool_runs(
    run_dirs: Sequence[Path | str],
    out_dir: Path | str,
    planners: Sequence[str] | None = None,
    paired_with: str | None = None,
) -> dict[str, Any]:
    """Pool the runs in `run_dirs` and write summary.json, table.md, table.csv and
    tradeoff.png (the pooled table) and pool.json (the sources) into `out_dir`.

    planners: the planners to pool (default: every planner of the runs), in table order.
    paired_with: a pooled planner; the summary then also compares its travel time with
    every other planner's on the episodes both finished (`paired_travel_times`).
    Returns the summary; it also holds each seed's own table under `per_seed`.
    """
    if not run_dirs:
        raise ValueError("pool: give at least one evaluation folder")
    dirs = [Path(d) for d in run_dirs]
    out = Path(out_dir)
    for d in dirs:
        if out.resolve() == d.resolve():
            raise ValueError(f"pool: --out {out} is one of the runs to pool; choose another folder")
    if (out / RUN_FILE).exists():
        raise ValueError(
            f"pool: --out {out} holds an evaluation run ({RUN_FILE}); choose another folder"
        )
    runs = [(d, *_load_run(d)) for d in dirs]
    if planners:  # only the pooled planners' settings and episodes matter
        runs = [(d, *_restricted(f, records, set(planners))) for d, f, records in runs]
    first_dir, first, _ = runs[0]
    free = (*RESUMABLE_KEYS, "seed")
    # Each run against all before it: the fixed keys of the first, every planner's
    # settings from whichever run had it first.
    settings: dict[str, str] = dict(first.get(PLANNER_SETTINGS_KEY, {}))
    for d, fingerprint, _ in runs[1:]:
        before = {**first, PLANNER_SETTINGS_KEY: settings}
        where = f"{d} (against the runs before it)"
        check_same_configuration(before, fingerprint, free, where, "pool runs of one configuration")
        for name, value in fingerprint.get(PLANNER_SETTINGS_KEY, {}).items():
            settings.setdefault(name, value)

    # (planner, seed, episode) -> record; a key held twice must agree.
    pooled: dict[tuple[str, int, int], dict[str, Any]] = {}
    origin: dict[tuple[str, int, int], Path] = {}
    for d, fingerprint, records in runs:
        seed = int(fingerprint["seed"])
        for (name, episode), record in records.items():
            key = (name, seed, episode)
            if key in pooled and episode_result(pooled[key]) != episode_result(record):
                raise ValueError(
                    f"pool: {origin[key]} and {d} disagree on {name}'s episode {episode} "
                    f"of seed {seed}; they cannot come from the same configuration"
                )
            pooled.setdefault(key, record)
            origin.setdefault(key, d)

    available = sorted({name for name, _, _ in pooled})
    chosen = list(planners) if planners else available
    unknown = [p for p in chosen if p not in available]
    if unknown:
        raise ValueError(f"pool: no episodes of planner(s) {unknown}; the runs hold {available}")
    episodes = {p: sorted((s, e) for name, s, e in pooled if name == p) for p in chosen}
    reference = chosen[0]
    for name in chosen[1:]:
        if episodes[name] != episodes[reference]:
            missing = sorted(set(episodes[reference]) - set(episodes[name]))
            extra = sorted(set(episodes[name]) - set(episodes[reference]))
            raise ValueError(
                f"pool: {name} and {reference} ran different episodes ({name} lacks "
                f"{len(missing)} (seed, episode) pairs, e.g. {missing[:3]}, and has {len(extra)} "
                f"more, e.g. {extra[:3]}); finish the runs or pool with --planners"
            )
    keys = episodes[reference]
    if paired_with is not None and paired_with not in chosen:
        raise ValueError(f"pool: --paired-with {paired_with!r} is not pooled; pooled: {chosen}")
    seeds = sorted({s for s, _ in keys})
    records = {p: [pooled[(p, s, e)] for s, e in keys] for p in chosen}
    summaries = {p: summarize_planner(records[p]) for p in chosen}
    per_scenario = summarize_by_scenario(records)
    per_seed = {
        str(seed): {
            p: summarize_planner(pooled[(p, s, e)] for s, e in keys if s == seed) for p in chosen
        }
        for seed in seeds
    }
    meta = {
        "suite": first["suite"],
        "seeds": seeds,
        "episodes_per_planner": len(keys),
        "planner_order": chosen,
        "title": f"{first['suite']} suite, seeds {', '.join(map(str, seeds))}, "
        f"{len(keys)} episodes",
    }
    if paired_with is not None:
        meta["paired_with"] = paired_with
        meta["paired"] = paired_travel_times(pooled, keys, chosen, paired_with)
    out.mkdir(parents=True, exist_ok=True)
    paths = write_report(
        out,
        summaries,
        {**meta, "per_seed": per_seed},
        chosen,
        title=meta["title"],
        per_scenario=per_scenario,
    )
    atomic_write_json(
        out / POOL_FILE,
        {
            "suite": first["suite"],
            "seeds": seeds,
            "runs": [
                {"dir": str(d), "seed": f["seed"], "planners": sorted({n for n, _ in r})}
                for d, f, r in runs
            ],
            PLANNER_SETTINGS_KEY: {p: settings[p] for p in chosen if p in settings},
        },
    )
    return {
        **meta,
        "planners": summaries,
        "per_seed": per_seed,
        "per_scenario": per_scenario,
        "paths": {k: str(v) for k, v in paths.items()},
    }
