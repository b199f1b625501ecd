"""`cidjax evaluate --world sumo`: cidjax's planners on cidjax's suites, in SUMO.

Episode `i` of seed `S` is the scenario `sample_scenario(suite, episode_seed(S, i))` (the
same start poses, speeds and styles as cidjax's world's episode `i`), run in SUMO with
SUMO seed `episode_seed(S, i)` and its drivers drawn from the same seed; the agent is
keyed with `episode_key(S, i)` folded with the step number. So the same seed gives the
same episodes and the same table, whatever the planner. The output folder is an
`EpisodeStore` (`episodes.jsonl` appended as episodes finish, a rerun resumes) and the
report files of `cidjax.evaluation.report` (summary.json, table.md, table.csv,
tradeoff.png, scenarios.png) plus GIFs drawn by cidjax's renderer from SUMO's poses
(the first collision of each planner, the first CID episode of each scenario).

Each record adds to `EpisodeResult`: `sumo_collision` / `box_collision` (which check saw
the ego's collision), `exo_collisions` (steps with two exo-vehicles overlapping),
`wall_s`, `sumo_s` (seconds inside libsumo), `agent_s` (inside `agent.act`), and, for
agents with beliefs, the classifier tallies on the episode's vehicles of each true
style (`style_final`: per true style, how many vehicles' filtered style ended on each
style; `keep_windows` / `keep_called_keep`: the decisions where a vehicle kept its lane
and how many of them the intent classifier called LANE_KEEP).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np

from cidjax.errors import UserError
from cidjax.evaluation.metrics import summarize_by_scenario, summarize_planner
from cidjax.evaluation.report import report_markdown, write_report
from cidjax.evaluation.runner import (
    OUTCOME_NAMES,
    SUITES,
    EpisodeResult,
    EpisodeTrace,
    episode_key,
    episode_seed,
    gif_chooser,
    run_record,
)
from cidjax.evaluation.store import EpisodeStore
from cidjax.external.sumo.runtime import sumo_version
from cidjax.external.sumo.world import SENSOR_RANGE_M, STEP_LENGTH_S, SumoWorld
from cidjax.interface import LANE_KEEP_AGENT, AgentProtocol
from cidjax.io import atomic_write_text
from cidjax.types import NUM_STYLES, Intent, Style
from cidjax.world import scenarios as world_scenarios
from cidjax.world.config import WorldConfig, default_world_config
from cidjax.world.export import lane_changes as count_lane_changes
from cidjax.world.types import Outcome

LANE_KEEP = "lane-keep"
"""The ego that always keeps its lane (TTC speed rule), beside cidjax's planners."""


@dataclasses.dataclass(frozen=True)
class SumoSettings:
    """What to run in SUMO and where to write it.

    Attributes:
      suite: one of `cidjax.evaluation.runner.SUITES`.
      planners: cidjax planner names and/or `lane-keep`, in table order.
      episodes, seed, out_dir, planner_overrides, gifs: as `EvalSettings`.
      step_length_s: SUMO's step, s (divides 0.25 s).
      sensor_range_m: the ego observes vehicles this close, m.
      car_following: the normal drivers' model, "Krauss" or "IDM" (`SumoWorld`).
    """

    suite: str = "scenario-1"
    planners: tuple[str, ...] = ("cid",)
    episodes: int = 2
    seed: int = 0
    out_dir: str = "results/sumo"
    planner_overrides: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()
    gifs: bool = True
    step_length_s: float = STEP_LENGTH_S
    sensor_range_m: float = SENSOR_RANGE_M
    car_following: str = "Krauss"

    def __post_init__(self) -> None:
        from cidjax.planning import planner_names

        if self.suite not in SUITES:
            raise UserError(f"unknown suite {self.suite!r}; allowed: {', '.join(SUITES)}")
        known = [*planner_names(), LANE_KEEP]
        unknown = [p for p in self.planners if p not in known]
        if unknown:
            raise UserError(f"unknown planner(s) {', '.join(unknown)}; allowed: {', '.join(known)}")
        if not self.planners or len(set(self.planners)) != len(self.planners):
            raise UserError(f"planners must be given once each, got {list(self.planners)}")
        if isinstance(self.episodes, bool) or int(self.episodes) != self.episodes:
            raise UserError(f"episodes must be a positive integer, got {self.episodes!r}")
        if self.episodes <= 0:
            raise UserError(f"episodes must be a positive integer, got {self.episodes!r}")
        if isinstance(self.seed, bool) or int(self.seed) != self.seed or self.seed < 0:
            raise UserError(f"seed must be a non-negative integer, got {self.seed!r}")

    def overrides_for(self, planner: str) -> dict[str, Any]:
        return dict(dict(self.planner_overrides).get(planner, ()))


def make_ego(
    name: str, settings: SumoSettings, num_vehicles: int, classifiers=None
) -> AgentProtocol:
    """The agent of ego `name` (`lane-keep` or a cidjax planner with its overrides)."""
    from cidjax.planning import make_agent

    if name == LANE_KEEP:
        return LANE_KEEP_AGENT
    try:
        return make_agent(
            name, classifiers, num_vehicles=num_vehicles, **settings.overrides_for(name)
        )
    except ValueError as error:
        raise UserError(f"planner {name}: {error}") from error


@jax.jit
def _act(agent, key, state, obs):
    """`agent.act` with the agent a traced argument (the CID variants of one size share
    one compiled program, as in cidjax's world)."""
    return agent.act(key, state, obs)


def classifier_tallies(record, info: dict[str, np.ndarray]) -> dict[str, Any]:
    """What the agent's classifiers said about the episode's vehicles.

    `style_final[s]`: for the vehicles of true style `s` at the last row the agent
    observed them (`info["observed"]`, the observation's valid mask; at least 5 rows),
    by `Style` name, how many ended with each filtered style (argmax of `style_probs`,
    `NUM_STYLES` counts). `keep_windows`: decisions (a full 1 s window of 5 observed rows)
    where a normal exo-vehicle kept its lane (true intent LANE_KEEP, i.e. lateral speed
    under `world.INTENT_SPEED`, over the window); `keep_called_keep`: how many of them
    the intent classifier called LANE_KEEP."""
    style_p = info.get("style_probs")
    intent_p = info.get("intent_probs")
    if style_p is None or intent_p is None:
        return {}
    valid = np.asarray(info.get("observed", record.valid)) & np.asarray(record.valid)
    style = np.asarray(record.style)
    intent = np.asarray(record.intent)
    rows, v = valid.shape
    style_p, intent_p = np.asarray(style_p)[:rows], np.asarray(intent_p)[:rows]
    final: dict[str, list[int]] = {s.name: [0] * NUM_STYLES for s in Style}
    for j in range(1, v):
        seen = np.nonzero(valid[:, j] & np.isfinite(style_p[:, j]).all(axis=-1))[0]
        if len(seen) < 5:
            continue
        last = int(seen[-1])
        true = Style(int(style[last, j])).name
        final[true][int(np.argmax(style_p[last, j]))] += 1
    windows = called = 0
    for t in range(4, rows):
        window_valid = valid[t - 4 : t + 1, 1:].all(axis=0)
        keeps = (intent[t - 4 : t + 1, 1:] == int(Intent.LANE_KEEP)).all(axis=0)
        normal = style[t, 1:] == int(Style.NORMAL)
        chosen = window_valid & keeps & normal
        windows += int(chosen.sum())
        called += int((chosen & (np.argmax(intent_p[t, 1:], axis=-1) == 0)).sum())
    return {"style_final": final, "keep_windows": windows, "keep_called_keep": called}


def run_episode(
    world: SumoWorld,
    suite: str,
    name: str,
    agent: AgentProtocol,
    seed: int,
    episode: int,
    config: WorldConfig,
    max_steps: int | None = None,
) -> tuple[dict[str, Any], EpisodeTrace]:
    """One episode of ego `name`: its record (the fields of `EpisodeResult` plus the
    SUMO ones of the module doc) and its trace (result and `EpisodeRecord`)."""
    t_start = time.perf_counter()
    scenario_seed = episode_seed(seed, episode)
    params = world_scenarios.sample_scenario(suite, scenario_seed, config)
    key = episode_key(seed, episode)
    obs = world.reset(params, scenario_seed)
    state = agent.init(world.road, key)
    limit = config.max_steps if max_steps is None else int(max_steps)
    infos: list[dict[str, np.ndarray]] = []
    observed: list[np.ndarray] = []
    agent_s = 0.0
    speeds: list[float] = []
    for step in range(limit):
        t0 = time.perf_counter()
        command, state, info = _act(agent, jax.random.fold_in(key, step), state, obs)
        command, info = jax.device_get((command, info))
        agent_s += time.perf_counter() - t0
        infos.append({k: np.asarray(v) for k, v in info.items()})
        observed.append(np.asarray(obs.valid))
        speeds.append(float(obs.speed[0]))
        world.step(command, obs)
        if world.done:
            break
        obs = world.observe()
    info_rows = {}
    if infos and infos[0]:
        for k in infos[0]:
            stacked = np.stack([i[k] for i in infos])
            info_rows[k] = np.concatenate([stacked, stacked[-1:]], axis=0)
        seen = np.stack(observed)
        info_rows["observed"] = np.concatenate([seen, seen[-1:]], axis=0)
    record = world.record(info_rows)
    outcome = int(record.outcome) if world.done else int(Outcome.TIMEOUT)
    decisions = len(infos)
    result = EpisodeResult(
        planner=name,
        episode=int(episode),
        seed=int(seed),
        scenario_seed=scenario_seed,
        scenario=world_scenarios.scenario_label(suite, scenario_seed),
        outcome=OUTCOME_NAMES.get(outcome, "timeout"),
        collision=outcome == int(Outcome.COLLISION),
        travel_time_s=float(world.time_s),
        sim_time_s=float(world.time_s),
        decisions=decisions,
        lane_changes=count_lane_changes(record),
        mean_speed_mps=float(np.mean(speeds)) if speeds else 0.0,
        batch_size=1,
        decision_latency_ms=1000.0 * agent_s / max(decisions, 1),
    )
    extra = {
        "sumo_collision": bool(world.sumo_collisions and _ego_in(world.sumo_collisions)),
        "box_collision": bool(world.box_collisions),
        "exo_collisions": int(np.asarray(record.exo_collision).sum()),
        "wall_s": round(time.perf_counter() - t_start, 3),
        "sumo_s": round(world.sumo_s + world.start_s, 3),
        "agent_s": round(agent_s, 3),
        **classifier_tallies(record, info_rows),
    }
    return {**result.as_dict(), **extra}, EpisodeTrace(result=result, record=record)


def _ego_in(collisions) -> bool:
    return any("ego" in (a, b) for _, a, b in collisions)


def fingerprint(settings: SumoSettings, config: WorldConfig, classifiers) -> dict[str, Any]:
    """The configuration a result folder is tied to (see `EpisodeStore`)."""
    from cidjax.planning import make_planner

    planner_settings = {
        p: LANE_KEEP if p == LANE_KEEP else repr(make_planner(p, **settings.overrides_for(p)))
        for p in sorted(settings.planners)
    }
    return {
        "world": "sumo",
        "sumo_version": sumo_version(),
        "suite": settings.suite,
        "world_config": repr(config),
        "step_length_s": settings.step_length_s,
        "sensor_range_m": settings.sensor_range_m,
        **({} if settings.car_following == "Krauss" else {"car_following": settings.car_following}),
        **run_record(settings, planner_settings, classifiers),
    }


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """`summarize_planner` plus the SUMO figures: collisions by check, SUMO's share of
    the wall time, the classifier shares on normal drivers (when the agent has
    classifiers)."""
    summary = summarize_planner(records)
    wall = sum(r["wall_s"] for r in records)
    summary["sumo_collisions"] = sum(r["sumo_collision"] for r in records)
    summary["box_collisions"] = sum(r["box_collision"] for r in records)
    summary["sumo_time_share"] = sum(r["sumo_s"] for r in records) / wall if wall else None
    summary["agent_time_share"] = sum(r["agent_s"] for r in records) / wall if wall else None
    with_beliefs = [r for r in records if "style_final" in r]
    if with_beliefs:
        normal = np.sum([r["style_final"]["NORMAL"] for r in with_beliefs], axis=0)
        summary["normal_vehicles"] = int(normal.sum())
        summary["normal_called_normal"] = int(normal[int(Style.NORMAL)])
        windows = sum(r["keep_windows"] for r in with_beliefs)
        summary["keep_windows"] = windows
        summary["keep_called_keep"] = sum(r["keep_called_keep"] for r in with_beliefs)
    return summary


def sumo_markdown(summaries: dict[str, dict[str, Any]]) -> str:
    """Per planner: collisions by check, SUMO's and the agent's share of the wall time
    and the classifier shares on normal drivers."""
    lines = [
        "**SUMO figures**",
        "",
        "| Planner | Collisions (SUMO / box) | SUMO share of wall time | Agent share | "
        "Normal drivers filtered normal | Keep windows called keep |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, s in summaries.items():
        share = s.get("sumo_time_share")
        agent = s.get("agent_time_share")
        if "normal_vehicles" in s and s["normal_vehicles"]:
            normal = f"{s['normal_called_normal']}/{s['normal_vehicles']} "
            normal += f"({s['normal_called_normal'] / s['normal_vehicles']:.2f})"
        else:
            normal = "-"
        if s.get("keep_windows"):
            keep = f"{s['keep_called_keep']}/{s['keep_windows']} "
            keep += f"({s['keep_called_keep'] / s['keep_windows']:.2f})"
        else:
            keep = "-"
        lines.append(
            f"| {name} | {s['sumo_collisions']} / {s['box_collisions']} | "
            f"{share:.2f} | {agent:.2f} | {normal} | {keep} |"
            if share is not None and agent is not None
            else f"| {name} | {s['sumo_collisions']} / {s['box_collisions']} | - | - | "
            f"{normal} | {keep} |"
        )
    return "\n".join(lines) + "\n"


def evaluate(
    settings: SumoSettings,
    config: WorldConfig | None = None,
    classifiers=None,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Run every planner of `settings` on the same SUMO episodes and write the report
    files. Returns the summary (the content of `summary.json`) with `table_markdown`."""
    from tqdm.auto import tqdm

    from cidjax.inference.online import load_default_classifiers

    config = config or default_world_config()
    classifiers = classifiers if classifiers is not None else load_default_classifiers()
    store = EpisodeStore(settings.out_dir, fingerprint(settings, config, classifiers))
    gif_wanted = gif_chooser() if settings.gifs else None
    traces: list[EpisodeTrace] = []
    total = len(settings.planners) * settings.episodes
    already = sum(store.done(p, e) for p in settings.planners for e in range(settings.episodes))
    with (
        SumoWorld(
            config, settings.step_length_s, settings.sensor_range_m, settings.car_following
        ) as world,
        tqdm(total=total, initial=already, desc="episodes", disable=not show_progress) as bar,
    ):
        for name in settings.planners:
            bar.set_postfix_str(name)
            pending = [e for e in range(settings.episodes) if not store.done(name, e)]
            if not pending:
                continue
            agent = make_ego(name, settings, world.num_vehicles, classifiers)
            for episode in pending:
                record, trace = run_episode(
                    world, settings.suite, name, agent, settings.seed, episode, config
                )
                store.append([record])
                if gif_wanted is not None and gif_wanted(trace.result):
                    traces.append(trace)
                bar.update(1)
    records = {p: store.planner_records(p, settings.episodes) for p in settings.planners}
    summaries = {p: summarize(records[p]) for p in settings.planners}
    per_scenario = summarize_by_scenario(records)
    meta = {
        "world": "sumo",
        "suite": settings.suite,
        "seed": settings.seed,
        "episodes_per_planner": settings.episodes,
        "planner_order": list(settings.planners),
        "sumo_version": sumo_version(),
        "step_length_s": settings.step_length_s,
    }
    title = f"SUMO, {settings.suite} suite, seed {settings.seed}"
    paths = write_report(
        settings.out_dir,
        summaries,
        meta,
        planner_order=list(settings.planners),
        title=title,
        per_scenario=per_scenario,
    )
    text = report_markdown(summaries, title, per_scenario) + "\n" + sumo_markdown(summaries)
    atomic_write_text(Path(settings.out_dir) / "table.md", text)
    if traces:
        from cidjax.evaluation.animate import write_episode_gifs

        write_episode_gifs(Path(settings.out_dir), traces)
    return {
        **meta,
        "planners": summaries,
        "paths": {k: str(v) for k, v in paths.items()},
        "table_markdown": text,
    }


def simulate(
    scenario: str,
    seed: int,
    planner: str = LANE_KEEP,
    num_steps: int | None = None,
    config: WorldConfig | None = None,
    overrides: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], EpisodeTrace]:
    """One SUMO episode of `scenario` (a suite or scenario name) with episode seed
    `seed` (the scenario's seed, as `cidjax simulate`), driven by `planner`. Returns the
    record and the trace (render it with `cidjax.world.render.render_gif`)."""
    config = config or default_world_config()
    world_scenarios.get_scenario(scenario)  # an unknown name: the UserError naming the known
    settings = SumoSettings(  # only the planner and its overrides are used here
        planners=(planner,),
        planner_overrides=((planner, tuple(sorted((overrides or {}).items()))),),
    )
    with SumoWorld(config) as world:
        agent = make_ego(planner, settings, world.num_vehicles)
        # episode_seed(0, seed) == seed: the same episode as `cidjax simulate --seed`.
        return run_episode(world, scenario, planner, agent, 0, seed, config, num_steps)
