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
import functools
import hashlib
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cidjax import __version__
from cidjax.evaluation.executor import (
    ExecutorSpec,
    TaskResult,
    WorkerContext,
    make_tasks,
    run_tasks,
)
from cidjax.evaluation.metrics import summarize_by_scenario, summarize_planner
from cidjax.evaluation.report import write_report
from cidjax.evaluation.store import WORLD_FILE, EpisodeStore
from cidjax.planning import make_agent, make_planner, planner_names
from cidjax.world import loop as world_loop
from cidjax.world import scenarios as world_scenarios
from cidjax.world.config import WorldConfig, default_world_config, save_world_config
from cidjax.world.export import lane_changes, steps_run, trim_record
from cidjax.world.types import EpisodeRecord, Outcome

SUITES = (
    "adversarial",
    "normal",
    "normal-dense",
    "normal-queue",
    *(f"scenario-{i}" for i in range(1, 6)),
)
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
        if self.batch_mode not in world_loop.BATCH_MODES:
            raise ValueError(
                f"batch_mode must be one of {world_loop.BATCH_MODES}, got {self.batch_mode!r}"
            )

    def overrides_for(self, planner: str) -> dict[str, Any]:
        return dict(dict(self.planner_overrides).get(planner, ()))


RESET_SALT = 0x5E5E7
"""`fold_in(episode_key, RESET_SALT)` resets the world of an episode; its steps use
`fold_in(episode_key, step)` (`cidjax.world.loop.step_keys`)."""


def episode_seed(seed: int, episode: int) -> int:
    """The world scenario seed of episode `episode` of a run with seed `seed`."""
    return int(seed) * 1_000_003 + int(episode)


def episode_key(seed: int, episode: int) -> jax.Array:
    """The PRNG key of episode `episode` (drives the world's and the planner's randomness)."""
    return jax.random.fold_in(jax.random.PRNGKey(int(seed)), int(episode))


def classifiers_sha256(classifiers: Any) -> str:
    """SHA-256 of the classifier weights (every leaf's bytes, in tree order)."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(classifiers):
        digest.update(np.asarray(leaf).tobytes())
    return digest.hexdigest()


@functools.cache
def source_sha256() -> str:
    """SHA-256 of the code that runs: every `.py` and `.yaml` file of the installed
    `cidjax` package (relative path and bytes, in path order), so that a table names the
    code that made it even between versions."""
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".yaml")):
        if "__pycache__" in path.parts:
            continue
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def code_label() -> str:
    """`cidjax <version>, source <first 12 hex digits of source_sha256>`."""
    return f"cidjax {__version__}, source {source_sha256()[:12]}"


def overrides_record(
    planner_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...],
) -> dict[str, dict[str, str]]:
    """Per planner, its overridden settings as reprs (JSON-safe, comparable)."""
    return {p: {k: repr(v) for k, v in kv} for p, kv in planner_overrides}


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
    return {
        "suite": settings.suite,
        "world_config": repr(world_config),
        **run_record(settings, planner_settings, classifiers),
    }


def run_record(settings: Any, planner_settings: dict[str, str], classifiers: Any) -> dict[str, Any]:
    """The fingerprint keys of every world's evaluation: seed, episodes, planners, their
    overrides and full settings (`planner_settings`), the classifier digest, the version.
    `settings` has `seed`, `episodes`, `planners` and `planner_overrides`."""
    return {
        "seed": settings.seed,
        "episodes": settings.episodes,
        "planners": sorted(settings.planners),
        "planner_overrides": overrides_record(settings.planner_overrides),
        "planner_settings": planner_settings,
        "classifiers_sha256": classifiers_sha256(classifiers),
        "cidjax_version": __version__,
    }


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """One finished episode of an evaluation: a line of `episodes.jsonl`.

    Attributes:
      planner, episode, seed: which run and episode; scenario_seed, scenario: the world
        scenario it drew (`world.scenarios.scenario_label`).
      outcome: "success", "collision", "missed_destination" or "timeout"; collision: bool.
      travel_time_s: s at the end (tables use successes only); sim_time_s: s simulated.
      decisions, lane_changes: decisions made and executed lane changes while it ran.
      mean_speed_mps: the ego's mean speed over the decisions, m/s.
      batch_size, decision_latency_ms: how it ran (measurements, not results).
    """

    planner: str
    episode: int
    seed: int
    scenario_seed: int
    scenario: str
    outcome: str
    collision: bool
    travel_time_s: float
    sim_time_s: float
    decisions: int
    lane_changes: int
    mean_speed_mps: float
    batch_size: int
    decision_latency_ms: float

    def as_dict(self) -> dict[str, Any]:
        """The JSON line of `episodes.jsonl`."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class EpisodeTrace:
    """One finished episode, in full: its result and its step-by-step record (host
    arrays, cut after the terminal row; `record.info` holds the beliefs the agent
    decided on at each row)."""

    result: EpisodeResult
    record: EpisodeRecord


def _episode_of(batched: Any, i: int) -> Any:
    """Episode `i` of a batched pytree."""
    return jax.tree.map(lambda a: a[i], batched)


def _scenario_labels(suite: str, seeds: Sequence[int]) -> list[str]:
    return [world_scenarios.scenario_label(suite, s) for s in seeds]


_CHUNK_PROGRAMS: dict[Any, Any] = {}
"""This process's compiled `run_chunk` programs, by `_program_key` (oldest dropped past
`MAX_CHUNK_PROGRAMS`)."""
MAX_CHUNK_PROGRAMS = 16


def _program_key(args: Any, config: WorldConfig, batch_mode: str) -> Any:
    """What a compiled `run_chunk` depends on: the arguments' tree structure (the static
    settings of the agent and planner live there) and leaf shapes, the world and the mode.
    The CID family (cid, cid-despot, pessimistic, optimistic) shares one key: their
    belief mode and importance sampling are leaves, not structure."""
    leaves, treedef = jax.tree.flatten(args)
    return treedef, _leaf_types(leaves), config, batch_mode


def _leaf_types(leaves: Sequence[Any]) -> tuple[tuple[tuple[int, ...], str], ...]:
    """(shape, dtype name) of each leaf (arrays or Python scalars)."""
    types = []
    for leaf in leaves:
        dtype = getattr(leaf, "dtype", None)
        types.append((np.shape(leaf), str(dtype if dtype is not None else np.result_type(leaf))))
    return tuple(types)


def chunk_program(
    keys: jax.Array, states: Any, agent: Any, config: WorldConfig, batch_mode: str
) -> tuple[Callable[..., Any], float]:
    """The compiled `run_chunk(keys, states, agent)` of these shapes and settings, from
    this process's cache or compiled now; and the seconds spent compiling (0.0 when
    cached). Planners that differ only in traced settings run one program."""
    key = _program_key((keys, states, agent), config, batch_mode)
    program = _CHUNK_PROGRAMS.get(key)
    if program is not None:
        return program, 0.0
    start = time.perf_counter()
    program = world_loop.run_chunk.lower(keys, states, agent, config, True, batch_mode).compile()
    if len(_CHUNK_PROGRAMS) >= MAX_CHUNK_PROGRAMS:
        del _CHUNK_PROGRAMS[next(iter(_CHUNK_PROGRAMS))]
    _CHUNK_PROGRAMS[key] = program
    return program, time.perf_counter() - start


def run_episodes(
    name: str,
    settings: EvalSettings,
    episodes: Sequence[int],
    world_config: WorldConfig,
    classifiers,
    progress: Callable[[int], None] | None = None,
    keep_trace: Callable[[EpisodeResult], bool] | None = None,
    on_batch: Callable[[list[EpisodeResult]], None] | None = None,
) -> tuple[list[EpisodeResult], list[EpisodeTrace], dict[str, float]]:
    """Run episodes `episodes` of the run `settings` with planner `name`,
    `settings.batch_size` at a time; `on_batch(results)` is called as each batch ends.

    Each episode is driven by one `cidjax.planning.Agent` (the classifiers plus the
    planner) through `cidjax.world.loop.run_chunk`. An episode's result depends only
    on (suite, seed, episode, planner, world), not on the batch it ran in, so any one of
    them can be run again alone (`cidjax replay`). Returns the results, the traces that
    `keep_trace(result)` asked for and timing figures (compile seconds, run seconds).
    """
    agent = make_agent(
        make_planner(name, **settings.overrides_for(name)),
        classifiers,
        num_vehicles=world_config.max_vehicles,
    )
    episodes = list(episodes)
    all_results: list[EpisodeResult] = []
    traces: list[EpisodeTrace] = []
    timing = {"compile_s": 0.0, "run_s": 0.0}
    if not episodes:
        return all_results, traces, timing
    batch = settings.batch_size
    sharding = world_loop.batch_sharding(batch)
    max_steps = world_config.max_steps
    for start in range(0, len(episodes), batch):
        chunk_episodes = episodes[start : start + batch]
        padded = chunk_episodes + [chunk_episodes[-1]] * (batch - len(chunk_episodes))
        seeds = [episode_seed(settings.seed, e) for e in padded]
        scenario = world_scenarios.sample_suite(settings.suite, seeds, world_config)
        keys = jnp.stack([episode_key(settings.seed, e) for e in padded])
        k_reset = jax.vmap(lambda k: jax.random.fold_in(k, RESET_SALT))(keys)
        states = world_loop.start_batch(k_reset, scenario, agent, world_config)
        initial = jax.device_get(states.world)
        states = world_loop.shard_batch(states, sharding)
        chunks = []
        step = 0
        run_s = 0.0
        while step < max_steps:
            n = min(settings.chunk_steps, max_steps - step)
            chunk_keys = world_loop.shard_batch(world_loop.step_keys(keys, step, n), sharding)
            fn, compile_s = chunk_program(
                chunk_keys, states, agent, world_config, settings.batch_mode
            )
            timing["compile_s"] += compile_s
            t0 = time.perf_counter()
            states, frames = fn(chunk_keys, states, agent)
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
        frames = jax.tree.map(lambda *c: np.concatenate(c, axis=1), *chunks)
        records = jax.device_get(jax.vmap(world_loop.episode_record)(initial, frames, states.world))
        labels = _scenario_labels(settings.suite, seeds)
        results = []
        for i, episode in enumerate(chunk_episodes):
            record = _episode_of(records, i)
            decisions = steps_run(record)
            outcome = int(record.outcome)
            result = EpisodeResult(
                planner=name,
                episode=episode,
                seed=settings.seed,
                scenario_seed=seeds[i],
                scenario=labels[i],
                outcome=OUTCOME_NAMES.get(outcome, "timeout"),
                collision=outcome == int(Outcome.COLLISION),
                travel_time_s=float(record.travel_time_s),
                sim_time_s=float(record.time_s[-1]),
                decisions=decisions,
                lane_changes=lane_changes(record),
                mean_speed_mps=float(np.mean(record.speed[1 : max(decisions, 1) + 1, 0])),
                batch_size=batch,
                decision_latency_ms=latency_ms,
            )
            results.append(result)
            if keep_trace is not None and keep_trace(result):
                traces.append(EpisodeTrace(result=result, record=trim_record(record)))
            if progress:
                progress(1)
        all_results += results
        if on_batch is not None:
            on_batch(results)
    return all_results, traces, timing


def evaluate(
    settings: EvalSettings,
    world_config: WorldConfig | None = None,
    classifiers=None,
    show_progress: bool = True,
    executor: ExecutorSpec | None = None,
) -> dict[str, Any]:
    """Evaluate `settings.planners` on `settings.suite` and write the report files.

    `world_config` defaults to the shipped world; the one used is saved as
    `DIR/world.yaml`. `executor` says where the episodes run (default: in this process;
    `ExecutorSpec("local")` on every core); the records are the same whichever.
    Returns the summary (the content of `summary.json`).
    """
    from tqdm.auto import tqdm

    from cidjax.inference.online import load_default_classifiers

    executor = executor or ExecutorSpec()
    world_config = world_config or default_world_config()
    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    planners = list(settings.planners) or planner_names()
    settings = dataclasses.replace(settings, planners=tuple(planners))
    store = EpisodeStore(settings.out_dir, fingerprint(settings, world_config, classifiers))
    save_world_config(world_config, store.out_dir / WORLD_FILE)
    pending = {p: [e for e in range(settings.episodes) if not store.done(p, e)] for p in planners}
    tasks = make_tasks(planners, pending, settings.batch_size)
    context = WorkerContext(
        settings=settings,
        world_config=world_config,
        classifiers=jax.device_get(classifiers),
        plugins=executor.plugins,
    )
    timings = {p: {"compile_s": 0.0, "run_s": 0.0} for p in planners}
    candidates: list[EpisodeTrace] = []
    total = len(planners) * settings.episodes
    already = total - sum(len(e) for e in pending.values())
    with tqdm(total=total, initial=already, desc="episodes", disable=not show_progress) as bar:

        def on_result(result: TaskResult) -> None:
            store.append(r.as_dict() for r in result.results)
            timings[result.task.planner]["compile_s"] += result.compile_s
            timings[result.task.planner]["run_s"] += result.run_s
            candidates.extend(result.traces)
            bar.set_postfix_str(result.task.planner)
            bar.update(len(result.results))

        run_tasks(executor, context, tasks, lambda p: program_key(settings, p), on_result)
    records = {p: store.planner_records(p, settings.episodes) for p in planners}
    summaries = {p: summarize_planner(records[p]) for p in planners}
    per_scenario = summarize_by_scenario(records)
    for name in planners:
        summaries[name]["compile_s"] = round(timings[name]["compile_s"], 2)
        summaries[name]["run_s"] = round(timings[name]["run_s"], 2)
    meta = {
        "suite": settings.suite,
        "seed": settings.seed,
        "episodes_per_planner": settings.episodes,
        "batch_size": settings.batch_size,
        "devices": len(jax.local_devices()),
        "planner_order": planners,
        "cidjax_version": __version__,
        "source_sha256": source_sha256(),
    }
    paths = write_report(
        settings.out_dir,
        summaries,
        meta,
        planner_order=planners,
        title=f"{settings.suite} suite, seed {settings.seed} ({code_label()})",
        per_scenario=per_scenario,
    )
    traces = chosen_traces(candidates, planners)
    if settings.gifs and traces:
        from cidjax.evaluation.animate import write_episode_gifs

        write_episode_gifs(Path(settings.out_dir), traces)
    return {
        **meta,
        "planners": summaries,
        "per_scenario": per_scenario,
        "paths": {k: str(v) for k, v in paths.items()},
    }


def program_key(settings: EvalSettings, planner: str) -> Any:
    """Which compiled program planner `planner` runs in `settings` (equal keys: one
    compile): a pytree planner's structure and leaf shapes, else the planner itself."""
    built = make_planner(planner, **settings.overrides_for(planner))
    leaves, treedef = jax.tree.flatten(built)
    if len(leaves) == 1 and leaves[0] is built:
        return ("static", built)
    return treedef, _leaf_types(leaves)


def gif_chooser() -> Callable[[EpisodeResult], bool]:
    """Keep the first collision of each planner and the first CID episode of each paper
    scenario (by the scenario label) among the episodes it is shown."""
    seen: set[tuple[str, str]] = set()

    def wanted(result: EpisodeResult) -> bool:
        keys = []
        if result.outcome == "collision":
            keys.append((result.planner, "collision"))
        if result.planner == "cid":
            keys.append(("cid", result.scenario))
        new = [k for k in keys if k not in seen]
        seen.update(new)
        return bool(new)

    return wanted


def chosen_traces(
    candidates: Sequence[EpisodeTrace], planners: Sequence[str]
) -> list[EpisodeTrace]:
    """The GIF traces of a run from its tasks' candidates (each task's own `gif_chooser`
    picks): `gif_chooser` again over them in planner and episode order, so the choice is
    the one a single in-order pass makes, whatever the tasks' order and executor."""
    order = {p: i for i, p in enumerate(planners)}
    wanted = gif_chooser()
    ranked = sorted(candidates, key=lambda t: (order[t.result.planner], t.result.episode))
    return [trace for trace in ranked if wanted(trace.result)]
