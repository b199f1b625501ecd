"""`cidjax evaluate --world highway-env`: cidjax's planners, a lane-keeping ego and
highway-env's own IDM/MOBIL ego on the same highway-env episodes.

Episode `i` of seed `S` resets the env with `episode_seed(S, i)` (the traffic and its
styles) and drives the agent with `episode_key(S, i)` folded with the step number, the
same rule as `cidjax.evaluation`, so the same seed gives the same table. The output
folder is an `EpisodeStore` (`episodes.jsonl` appended as episodes finish, a rerun
resumes) and the report files of `cidjax.evaluation.report` (summary.json, table.md,
table.csv, tradeoff.png), with the distance each ego covered added to the summary and to
table.md.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cidjax.errors import UserError
from cidjax.evaluation.metrics import mean_interval, summarize_planner
from cidjax.evaluation.report import report_markdown, write_report
from cidjax.evaluation.runner import (
    EpisodeResult,
    episode_key,
    episode_seed,
    run_record,
)
from cidjax.evaluation.store import EpisodeStore
from cidjax.external.highway_env.adapter import (
    SCENARIOS,
    TRAFFIC,
    HighwayEnvWorld,
    get_scenario,
    get_traffic,
)
from cidjax.interface import LANE_KEEP_AGENT, AgentProtocol
from cidjax.io import atomic_write_text

ENV_EGOS = {
    "idm-mobil": "highway_env.vehicle.behavior.IDMVehicle (highway-env's own ego driver)",
    "lane-keep": "cidjax.interface.LANE_KEEP_AGENT (LANE_KEEP, TTC speed rule)",
}
"""Egos beside the cidjax planners: highway-env's IDM/MOBIL vehicle and the lane keeper."""

EGO_RENDER_COLOR = (0, 255, 255)
"""The ego's colour in `record_gif` (cyan, as cidjax's renderer; red once crashed)."""

DEFAULT_EGOS = ("cid", "optimistic", "idm-mobil", "lane-keep")
"""The egos of `--world highway-env` when `--planners` is not given."""


@dataclasses.dataclass(frozen=True)
class HighwaySettings:
    """What to run in highway-env and where to write it.

    Attributes:
      scenario: a name of `adapter.SCENARIOS` (highway, merge, merge-dense).
      traffic: a name of `adapter.TRAFFIC` (erratic: 30 % erratic cidjax styles; normal).
      planners: cidjax planner names and/or `ENV_EGOS` names, in table order.
      episodes, seed, out_dir: as `cidjax.evaluation.EvalSettings`.
      duration_s: s per episode (None: the scenario's).
      planner_overrides: per planner, keyword overrides of its settings.
      num_vehicles: V, observation slots (ego + V-1 nearest).
    """

    scenario: str = "highway"
    traffic: str = "erratic"
    planners: tuple[str, ...] = DEFAULT_EGOS
    episodes: int = 10
    seed: int = 0
    out_dir: str = "results/highway-env"
    duration_s: float | None = None
    planner_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    num_vehicles: int = 12

    def __post_init__(self) -> None:
        from cidjax.planning import planner_names

        get_scenario(self.scenario)
        get_traffic(self.traffic)
        known = [*planner_names(), *ENV_EGOS]
        unknown = [p for p in self.planners if p not in known]
        if unknown:
            raise UserError(f"unknown ego(s) {', '.join(unknown)}; allowed: {', '.join(known)}")
        if not self.planners or len(set(self.planners)) != len(self.planners):
            raise UserError(f"planners must be given once each, got {list(self.planners)}")
        for name in ("episodes", "num_vehicles"):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or value <= 0:
                raise UserError(f"{name} must be a positive integer, got {value!r}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise UserError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise UserError(f"duration must be > 0 s, got {self.duration_s!r}")

    def overrides_for(self, planner: str) -> dict[str, Any]:
        return dict(dict(self.planner_overrides).get(planner, ()))

    @property
    def label(self) -> str:
        return f"{self.scenario}/{self.traffic}"


def make_ego(name: str, settings: HighwaySettings, classifiers=None) -> AgentProtocol | None:
    """The agent of ego `name` (None for highway-env's IDM/MOBIL ego)."""
    from cidjax.planning import make_agent

    if name == "idm-mobil":
        return None
    if name == "lane-keep":
        return LANE_KEEP_AGENT
    try:
        return make_agent(
            name, classifiers, num_vehicles=settings.num_vehicles, **settings.overrides_for(name)
        )
    except ValueError as error:
        raise UserError(f"planner {name}: {error}") from error


def run_episode(
    world: HighwayEnvWorld,
    name: str,
    agent: AgentProtocol | None,
    act: Callable | None,
    seed: int,
    episode: int,
    on_step: Callable[[HighwayEnvWorld], None] | None = None,
) -> dict[str, Any]:
    """One episode of ego `name` (`act` = the jitted `agent.act`); its record (the
    fields of `EpisodeResult` plus `distance_m`)."""
    scenario_seed = episode_seed(seed, episode)
    key = episode_key(seed, episode)
    obs = world.reset(scenario_seed, ego="idm-mobil" if agent is None else "agent")
    state = None if agent is None else agent.init(world.road, key)
    steps = lane_changes = 0
    speeds: list[float] = []
    decide_s = 0.0
    max_steps = int(np.ceil(world.duration_s / 0.25 - 1e-9))
    report = None
    if on_step is not None:
        on_step(world)
    for step in range(max_steps):
        command = None
        if agent is not None and act is not None:
            t0 = time.perf_counter()
            command, state, _ = act(jax.random.fold_in(key, step), state, obs)
            jax.block_until_ready(command)
            decide_s += time.perf_counter() - t0
        target_before = world.target_lane if agent is not None else world.ego.target_lane_index
        speeds.append(float(world.ego.speed))
        report = world.step(command, obs)
        steps += 1
        if agent is not None:
            lane_changes += int(world.target_lane != target_before)
        else:
            lane_changes += int(world.ego.target_lane_index != target_before)
        if on_step is not None:
            on_step(world)
        if report.done:
            break
        obs = world.observe()
    assert report is not None
    outcome = report.outcome if report.done else "timeout"
    result = EpisodeResult(
        planner=name,
        episode=int(episode),
        seed=int(seed),
        scenario_seed=scenario_seed,
        scenario=f"{world.scenario.name}/{_traffic_name(world)}",
        outcome=outcome,
        collision=outcome == "collision",
        travel_time_s=float(world.time_s),
        sim_time_s=float(world.time_s),
        decisions=steps,
        lane_changes=lane_changes,
        mean_speed_mps=float(np.mean(speeds)) if speeds else 0.0,
        batch_size=1,
        decision_latency_ms=1000.0 * decide_s / max(steps, 1),
    )
    return {**result.as_dict(), "distance_m": round(world.distance_m, 3)}


def _traffic_name(world: HighwayEnvWorld) -> str:
    for name, fractions in TRAFFIC.items():
        if fractions == world.traffic:
            return name
    return "custom"


def fingerprint(settings: HighwaySettings, classifiers) -> dict[str, Any]:
    """The configuration a result folder is tied to (see `EpisodeStore`)."""
    from cidjax.planning import make_planner

    planner_settings = {
        p: ENV_EGOS[p] if p in ENV_EGOS else repr(make_planner(p, **settings.overrides_for(p)))
        for p in sorted(settings.planners)
    }
    scenario = get_scenario(settings.scenario)
    return {
        "world": "highway-env",
        "highway_env_version": importlib.metadata.version("highway-env"),
        "scenario": repr(scenario),
        "traffic": settings.traffic,
        "duration_s": settings.duration_s or scenario.duration_s,
        "num_vehicles": settings.num_vehicles,
        **run_record(settings, planner_settings, classifiers),
    }


def summarize(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """`summarize_planner` plus the distance covered: `distance_mean_m` and its 95 %
    interval over all episodes, and `distance_no_collision_mean_m` over the episodes
    without a collision."""
    summary = summarize_planner(records)
    mean, ci = mean_interval([r["distance_m"] for r in records])
    clean, _ = mean_interval([r["distance_m"] for r in records if not r["collision"]])
    summary["distance_mean_m"] = mean
    summary["distance_ci_m"] = list(ci) if ci else None
    summary["distance_no_collision_mean_m"] = clean
    summary["mean_speed_mps"] = float(np.mean([r["mean_speed_mps"] for r in records]))
    summary["lane_changes_mean"] = float(np.mean([r["lane_changes"] for r in records]))
    return summary


def distance_markdown(summaries: dict[str, dict[str, Any]], reference: str | None) -> str:
    """Collisions and distance per ego; the distance as a fraction of `reference`'s."""
    ref = summaries.get(reference, {}).get("distance_mean_m") if reference else None
    lines = [
        "**Distance covered**",
        "",
        "| Ego | Collisions | Distance (m) | 95% CI (m) | Without collision (m) | "
        + (f"vs {reference} | " if ref else "")
        + "Mean speed (m/s) | Lane changes |",
        "|---|---:|---:|---:|---:|" + ("---:|" if ref else "") + "---:|---:|",
    ]
    for name, s in summaries.items():
        ci = s["distance_ci_m"]
        clean = s["distance_no_collision_mean_m"]
        cells = [
            name,
            f"{s['collisions']}/{s['episodes']}",
            f"{s['distance_mean_m']:.0f}",
            f"[{ci[0]:.0f}, {ci[1]:.0f}]" if ci else "-",
            f"{clean:.0f}" if clean is not None else "-",
        ]
        if ref:
            cells.append(f"{s['distance_mean_m'] / ref:.2f}")
        cells += [f"{s['mean_speed_mps']:.1f}", f"{s['lane_changes_mean']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def evaluate(
    settings: HighwaySettings, classifiers=None, show_progress: bool = True
) -> dict[str, Any]:
    """Run every ego of `settings` on the same episodes and write the report files.
    Returns the summary (the content of `summary.json`) with `table_markdown`."""
    from tqdm.auto import tqdm

    from cidjax.inference.online import load_default_classifiers

    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    store = EpisodeStore(settings.out_dir, fingerprint(settings, classifiers))
    world = HighwayEnvWorld(
        settings.scenario,
        settings.traffic,
        num_vehicles=settings.num_vehicles,
        duration_s=settings.duration_s,
    )
    compile_s: dict[str, float] = {}
    total = len(settings.planners) * settings.episodes
    already = sum(store.done(p, e) for p in settings.planners for e in range(settings.episodes))
    with tqdm(total=total, initial=already, desc="episodes", disable=not show_progress) as bar:
        for name in settings.planners:
            bar.set_postfix_str(name)
            pending = [e for e in range(settings.episodes) if not store.done(name, e)]
            if not pending:
                continue
            agent = make_ego(name, settings, classifiers)
            act = None
            compile_s[name] = 0.0
            if agent is not None:
                act = jax.jit(agent.act)
                t0 = time.perf_counter()
                obs = world.reset(episode_seed(settings.seed, pending[0]))
                key = episode_key(settings.seed, pending[0])
                jax.block_until_ready(act(key, agent.init(world.road, key), obs))
                compile_s[name] = time.perf_counter() - t0
            for episode in pending:
                record = run_episode(world, name, agent, act, settings.seed, episode)
                store.append([record])
                bar.update(1)
    world.close()
    summaries = {
        p: summarize(store.planner_records(p, settings.episodes)) for p in settings.planners
    }
    for name, seconds in compile_s.items():
        summaries[name]["compile_s"] = round(seconds, 2)
    meta = {
        "world": "highway-env",
        "suite": settings.label,
        "scenario": settings.scenario,
        "traffic": settings.traffic,
        "env_id": SCENARIOS[settings.scenario].env_id,
        "duration_s": settings.duration_s or SCENARIOS[settings.scenario].duration_s,
        "seed": settings.seed,
        "episodes_per_planner": settings.episodes,
        "planner_order": list(settings.planners),
        "highway_env_version": importlib.metadata.version("highway-env"),
    }
    title = (
        f"highway-env {settings.scenario} ({meta['env_id']}), {settings.traffic} traffic, "
        f"seed {settings.seed}"
    )
    paths = write_report(
        settings.out_dir, summaries, meta, planner_order=list(settings.planners), title=title
    )
    reference = "idm-mobil" if "idm-mobil" in summaries else None
    text = report_markdown(summaries, title) + "\n" + distance_markdown(summaries, reference)
    atomic_write_text(Path(settings.out_dir) / "table.md", text)
    return {
        **meta,
        "planners": summaries,
        "paths": {k: str(v) for k, v in paths.items()},
        "table_markdown": text,
    }


def record_gif(
    path: Path | str,
    planner: str = "cid",
    scenario: str = "highway",
    traffic: str = "erratic",
    seed: int = 0,
    episode: int = 0,
    duration_s: float = 20.0,
    fps: int = 4,
    every: int = 1,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run one episode with highway-env's rgb_array rendering and write it as a GIF
    (one frame per `every` decisions, `fps` frames/s). Returns the episode's record."""
    import imageio.v2 as imageio

    settings = HighwaySettings(
        scenario=scenario,
        traffic=traffic,
        planners=(planner,),
        seed=seed,
        duration_s=duration_s,
        planner_overrides=((planner, tuple(sorted((overrides or {}).items()))),),
    )
    world = HighwayEnvWorld(scenario, traffic, render_mode="rgb_array", duration_s=duration_s)
    agent = make_ego(planner, settings)
    act = jax.jit(agent.act) if agent is not None else None
    frames: list[Any] = []

    def grab(w: HighwayEnvWorld) -> None:
        w.ego.color = None if w.ego.crashed else EGO_RENDER_COLOR
        frame = w.render()
        if frame is not None:
            frames.append(frame)

    record = run_episode(world, planner, agent, act, seed, episode, on_step=grab)
    world.close()
    imageio.mimsave(path, frames[::every], duration=1000.0 / fps, loop=0)
    return record
