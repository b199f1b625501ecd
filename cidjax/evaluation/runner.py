"""Batch evaluation of planners on a scenario suite: the paper's Tables II and III.

`evaluate(settings)` runs every requested planner on the same N episodes (episode `i`
of seed `S` is the world scenario `(suite, episode_seed(S, i))` with the PRNG key
`fold_in(PRNGKey(S), i)`, whatever the planner), appends one JSON line per finished
episode to `DIR/episodes.jsonl` as each batch finishes, and writes the summary, tables,
trade-off plot and chosen GIFs at the end. An interrupted run resumes where it stopped:
finished episodes are read back, never rerun.
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cidjax import __version__
from cidjax.evaluation import loop
from cidjax.evaluation.metrics import summarize_by_scenario, summarize_planner
from cidjax.evaluation.report import write_report
from cidjax.evaluation.store import WORLD_FILE, EpisodeStore
from cidjax.planning import make_planner, planner_names
from cidjax.world import scenarios as world_scenarios
from cidjax.world.config import WorldConfig, default_world_config, save_world_config
from cidjax.world.types import Outcome

SUITES = ("adversarial", "normal", *(f"scenario-{i}" for i in range(1, 6)))
"""Suites `cidjax evaluate --suite` accepts."""

OUTCOME_NAMES = {
    int(Outcome.SUCCESS): "success",
    int(Outcome.COLLISION): "collision",
    int(Outcome.MISSED_DESTINATION): "missed_destination",
    int(Outcome.TIMEOUT): "timeout",
}


@dataclasses.dataclass(frozen=True)
class EvalSettings:
    """What to evaluate and where to write it.

    Attributes:
      suite: one of `SUITES`.
      planners: planner names (see `cidjax.planning.planner_names()`), in table order.
      episodes: N > 0 episodes per planner.
      seed: the run's seed; same seed -> same table.
      out_dir: the output folder.
      batch_size: episodes run at once (vmapped, sharded over local devices).
      chunk_steps: 0.25 s steps per jitted call (progress granularity).
      planner_overrides: per planner name, keyword overrides of its settings.
      gifs: write the default GIFs (first collision of each planner, one CID episode of
        each paper scenario).
      batch_mode: "map" (episodes one after another in one computation; best on a CPU)
        or "vmap" (all at once; for accelerators). Results are the same.
    """

    suite: str = "adversarial"
    planners: tuple[str, ...] = ()
    episodes: int = 10
    seed: int = 0
    out_dir: str = "results/evaluate"
    batch_size: int = 8
    chunk_steps: int = 40
    planner_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    gifs: bool = True
    batch_mode: str = "map"

    def __post_init__(self) -> None:
        if self.suite not in SUITES:
            raise ValueError(f"unknown suite {self.suite!r}; allowed: {', '.join(SUITES)}")
        known = planner_names()
        unknown = [p for p in self.planners if p not in known]
        if unknown:
            raise ValueError(
                f"unknown planner(s) {', '.join(unknown)}; known planners: {', '.join(known)} "
                "(a planner of your own: register it in a module given as --plugin)"
            )
        if len(set(self.planners)) != len(self.planners):
            raise ValueError(f"planners must not repeat, got {list(self.planners)}")
        for name in ("episodes", "batch_size", "chunk_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value <= 0:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.batch_mode not in loop.BATCH_MODES:
            raise ValueError(
                f"batch_mode must be one of {loop.BATCH_MODES}, got {self.batch_mode!r}"
            )

    def overrides_for(self, planner: str) -> dict[str, Any]:
        return dict(dict(self.planner_overrides).get(planner, ()))


def episode_seed(seed: int, episode: int) -> int:
    """The world scenario seed of episode `episode` of a run with seed `seed`."""
    return int(seed) * 1_000_003 + int(episode)


def episode_key(seed: int, episode: int) -> jax.Array:
    """The PRNG key of episode `episode` (drives the world's and the planner's randomness)."""
    return jax.random.fold_in(jax.random.PRNGKey(int(seed)), int(episode))


def fingerprint(
    settings: EvalSettings, world_config: WorldConfig, classifiers: Any
) -> dict[str, Any]:
    """The configuration a result folder is tied to (see `EpisodeStore`): the suite,
    seed, world, every planner's full settings (its frozen dataclass, config included)
    and a digest of the classifier weights, so that a resume with other settings or
    weights is refused instead of mixing results."""
    planner_settings = {
        p: repr(make_planner(p, **settings.overrides_for(p))) for p in sorted(settings.planners)
    }
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(classifiers):
        digest.update(np.asarray(leaf).tobytes())
    return {
        "suite": settings.suite,
        "seed": settings.seed,
        "episodes": settings.episodes,
        "planners": sorted(settings.planners),
        "planner_overrides": {
            p: {k: repr(v) for k, v in kv} for p, kv in settings.planner_overrides
        },
        "planner_settings": planner_settings,
        "classifiers_sha256": digest.hexdigest(),
        "world_config": repr(world_config),
        "cidjax_version": __version__,
    }


@dataclasses.dataclass
class EpisodeTrace:
    """The host copy of one finished episode's frames (for GIFs), plus its record."""

    record: dict[str, Any]
    scenario: Any
    frames: Any


def _scenario_labels(suite: str, seeds: Sequence[int]) -> list[str]:
    return [world_scenarios.scenario_label(suite, s) for s in seeds]


def run_planner(
    name: str,
    settings: EvalSettings,
    store: EpisodeStore,
    world_config: WorldConfig,
    classifiers,
    progress: Callable[[int], None] | None = None,
    keep_trace: Callable[[dict[str, Any]], bool] | None = None,
) -> tuple[list[EpisodeTrace], dict[str, float]]:
    """Run the pending episodes of planner `name`, appending each batch to `store`.

    Returns the traces that `keep_trace(record)` asked for and timing figures
    (compile seconds, run seconds).
    """
    pending = [e for e in range(settings.episodes) if not store.done(name, e)]
    _, traces, timing = run_episodes(
        name,
        settings,
        pending,
        world_config,
        classifiers,
        progress=progress,
        keep_trace=keep_trace,
        on_batch=store.append,
    )
    return traces, timing


def run_episodes(
    name: str,
    settings: EvalSettings,
    episodes: Sequence[int],
    world_config: WorldConfig,
    classifiers,
    progress: Callable[[int], None] | None = None,
    keep_trace: Callable[[dict[str, Any]], bool] | None = None,
    on_batch: Callable[[list[dict[str, Any]]], None] | None = None,
) -> tuple[list[dict[str, Any]], list[EpisodeTrace], dict[str, float]]:
    """Run episodes `episodes` of the run `settings` with planner `name`,
    `settings.batch_size` at a time; `on_batch(records)` is called as each batch ends.

    An episode's result depends only on (suite, seed, episode, planner, world), not on the
    batch it ran in, so any one of them can be run again alone (`cidjax replay`).
    Returns the records, the traces that `keep_trace(record)` asked for and timing
    figures (compile seconds, run seconds).
    """
    planner = make_planner(name, **settings.overrides_for(name))
    episodes = list(episodes)
    all_records: list[dict[str, Any]] = []
    traces: list[EpisodeTrace] = []
    timing = {"compile_s": 0.0, "run_s": 0.0}
    if not episodes:
        return all_records, traces, timing
    batch = settings.batch_size
    sharding = loop.batch_sharding(batch)
    compiled = None
    max_steps = world_config.max_steps
    for start in range(0, len(episodes), batch):
        chunk_episodes = episodes[start : start + batch]
        padded = chunk_episodes + [chunk_episodes[-1]] * (batch - len(chunk_episodes))
        seeds = [episode_seed(settings.seed, e) for e in padded]
        scenario = world_scenarios.sample_suite(settings.suite, seeds, world_config)
        keys = jnp.stack([episode_key(settings.seed, e) for e in padded])
        k_reset = jax.vmap(lambda k: jax.random.fold_in(k, 0x5E5E7))(keys)
        states = loop.init_batch(k_reset, scenario, world_config, planner, classifiers)
        states = loop.shard_batch(states, sharding)
        chunks = []
        step = 0
        run_s = 0.0
        while step < max_steps:
            n = min(settings.chunk_steps, max_steps - step)
            chunk_keys = loop.shard_batch(loop.step_keys(keys, step, n), sharding)
            if compiled is None or n != settings.chunk_steps:
                t0 = time.perf_counter()
                fn = loop.run_chunk.lower(
                    chunk_keys,
                    states,
                    classifiers,
                    world_config,
                    planner,
                    n,
                    True,
                    settings.batch_mode,
                ).compile()
                if n == settings.chunk_steps:
                    compiled = fn
                timing["compile_s"] += time.perf_counter() - t0
            else:
                fn = compiled
            t0 = time.perf_counter()
            states, frames = fn(chunk_keys, states, classifiers)
            done = np.asarray(states.world.done)
            run_s += time.perf_counter() - t0
            chunks.append(jax.device_get(frames))
            step += n
            if progress:
                progress(0)
            if done.all():
                break
        timing["run_s"] += run_s
        latency_ms = 1000.0 * run_s / max(step, 1)
        final = jax.device_get(states)
        frames = jax.tree.map(lambda *c: np.concatenate(c, axis=1), *chunks)
        labels = _scenario_labels(settings.suite, seeds)
        records = []
        for i, episode in enumerate(chunk_episodes):
            outcome = int(final.world.outcome[i])
            record = {
                "planner": name,
                "episode": episode,
                "seed": settings.seed,
                "scenario_seed": seeds[i],
                "scenario": labels[i],
                "outcome": OUTCOME_NAMES.get(outcome, "timeout"),
                "collision": outcome == int(Outcome.COLLISION),
                "travel_time_s": float(final.world.travel_time_s[i]),
                "sim_time_s": float(final.world.time_s[i]),
                "decisions": int(final.decisions[i]),
                "lane_changes": int(final.lane_changes[i]),
                "mean_speed_mps": float(
                    np.mean(frames.speed[i, : max(int(final.decisions[i]), 1), 0])
                ),
                "batch_size": batch,
                "decision_latency_ms": latency_ms,
            }
            records.append(record)
            if keep_trace is not None and keep_trace(record):
                traces.append(
                    EpisodeTrace(
                        record=record,
                        scenario=jax.tree.map(lambda a, i=i: np.asarray(a[i]), scenario),
                        frames=jax.tree.map(lambda a, i=i: a[i], frames),
                    )
                )
            if progress:
                progress(1)
        all_records += records
        if on_batch is not None:
            on_batch(records)
    return all_records, traces, timing


def evaluate(
    settings: EvalSettings,
    world_config: WorldConfig | None = None,
    classifiers=None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Evaluate `settings.planners` on `settings.suite` and write the report files.

    `world_config` defaults to the shipped world; the one used is saved as
    `DIR/world.yaml`. Returns the summary (the content of `summary.json`).
    """
    from tqdm.auto import tqdm

    from cidjax.inference.online import load_default_classifiers

    world_config = world_config or default_world_config()
    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    planners = list(settings.planners) or planner_names()
    settings = dataclasses.replace(settings, planners=tuple(planners))
    store = EpisodeStore(settings.out_dir, fingerprint(settings, world_config, classifiers))
    save_world_config(world_config, store.out_dir / WORLD_FILE)
    gif_wanted = _gif_chooser(settings) if settings.gifs else None
    traces: list[EpisodeTrace] = []
    timings = {}
    total = len(planners) * settings.episodes
    already = sum(store.done(p, e) for p in planners for e in range(settings.episodes))
    with tqdm(total=total, initial=already, desc="episodes", disable=not show_progress) as bar:
        for name in planners:
            bar.set_postfix_str(name)
            found, timings[name] = run_planner(
                name,
                settings,
                store,
                world_config,
                classifiers,
                progress=lambda n: bar.update(n),
                keep_trace=gif_wanted,
            )
            traces += found
    records = {p: store.planner_records(p, settings.episodes) for p in planners}
    summaries = {p: summarize_planner(records[p]) for p in planners}
    per_scenario = summarize_by_scenario(records)
    for name in planners:
        summaries[name]["compile_s"] = round(timings[name]["compile_s"], 2)
    meta = {
        "suite": settings.suite,
        "seed": settings.seed,
        "episodes_per_planner": settings.episodes,
        "batch_size": settings.batch_size,
        "devices": len(jax.local_devices()),
        "planner_order": planners,
    }
    paths = write_report(
        settings.out_dir,
        summaries,
        meta,
        planner_order=planners,
        per_scenario=per_scenario,
    )
    if settings.gifs and traces:
        from cidjax.evaluation.animate import write_episode_gifs

        write_episode_gifs(Path(settings.out_dir), traces)
    return {
        **meta,
        "planners": summaries,
        "per_scenario": per_scenario,
        "paths": {k: str(v) for k, v in paths.items()},
    }


def _gif_chooser(settings: EvalSettings) -> Callable[[dict[str, Any]], bool]:
    """Keep the first collision of each planner and the first CID episode of each paper
    scenario (by the scenario label) among the episodes run now."""
    seen: set[tuple[str, str]] = set()

    def wanted(record: dict[str, Any]) -> bool:
        keys = []
        if record["outcome"] == "collision":
            keys.append((record["planner"], "collision"))
        if record["planner"] == "cid":
            keys.append(("cid", record["scenario"]))
        new = [k for k in keys if k not in seen]
        seen.update(new)
        return bool(new)

    return wanted
