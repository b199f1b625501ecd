"""Throughput of `cidjax evaluate`: compile time, decisions per second in the loop and
episodes per minute per planner, a profile of the closed loop, and serial against
parallel runs of the same episodes, all in one run.

    .venv/bin/python benchmarks/evaluate_throughput.py                       # default.yaml
    .venv/bin/python benchmarks/evaluate_throughput.py --planners cid,reactive --episodes 4
    .venv/bin/python benchmarks/evaluate_throughput.py --config configs/evaluation/paper.yaml \
        --planners cid --episodes 8 --workers 2 --out out/throughput.json

Three parts:

1. **Serial**: `evaluate(..., ExecutorSpec("serial"))` on the config's settings: per
   planner its compile seconds, run seconds (inside the compiled chunks), decisions
   (steps the episodes ran), decisions per second in the loop and episodes per minute.
2. **Profile** of one search planner (`--profile-planner`, default the first CID-family
   planner run): per step of the loop, the world alone (a lane-keeping agent), the
   world with inference (the max-likelihood planner: classifiers, filter, no search),
   the planner's whole loop; and the decision itself, `jit(agent.act)` on states the
   loop visited (each running episode at the start of every chunk), on part 1's first
   batch, reusing its compiled programs; their ratio is what the loop adds around a
   decision.
3. **Parallel**: the same evaluation with `ExecutorSpec("local", workers=W)`; the wall
   times of both, their ratio, and whether the records are equal.

The compilation cache is off (cold compiles, as a fresh machine has them) unless
`--cache` is given. The machine's load average is printed: on a shared CPU the
figures are upper bounds of what an idle machine gives.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs/evaluation/default.yaml"
CID_FAMILY = ("cid", "cid-despot", "pessimistic", "optimistic")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), help="evaluation YAML")
    parser.add_argument("--planners", help="comma-separated planners (default: the config's)")
    parser.add_argument("--episodes", type=int, help="episodes per planner (default: config)")
    parser.add_argument("--batch-size", type=int, help="episodes per task (default: config)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=0, help="parallel workers (0: cores)")
    parser.add_argument("--profile-planner", help="planner to profile (default: first CID)")
    parser.add_argument("--no-parallel", action="store_true", help="skip part 3")
    parser.add_argument("--cache", action="store_true", help="keep the compilation cache on")
    parser.add_argument("--out", help="also write the figures to this JSON file")
    return parser.parse_args(argv)


def settings_of(args: argparse.Namespace, out_dir: str):
    from cidjax.commands.evaluate import load_eval_config
    from cidjax.evaluation.runner import EvalSettings

    config = load_eval_config(args.config)
    planners = args.planners.split(",") if args.planners else config.get("planners", [])
    overrides = config.get("planner_overrides", {}) or {}
    return EvalSettings(
        suite=config.get("suite", "adversarial"),
        planners=tuple(planners),
        episodes=args.episodes or config.get("episodes", 2),
        seed=args.seed,
        out_dir=out_dir,
        batch_size=args.batch_size or config.get("batch_size", 2),
        chunk_steps=config.get("chunk_steps", 40),
        planner_overrides=tuple(
            (name, tuple(sorted(kv.items()))) for name, kv in sorted(overrides.items())
        ),
        gifs=False,
        batch_mode=config.get("batch_mode", "map"),
    )


def timed_evaluate(settings, executor) -> tuple[float, dict, dict]:
    """Wall seconds, summary and records (without measurements) of one evaluation."""
    from cidjax.evaluation.runner import evaluate
    from cidjax.evaluation.store import episode_result, read_episode_records

    start = time.perf_counter()
    summary = evaluate(settings, show_progress=False, executor=executor)
    wall = time.perf_counter() - start
    records = read_episode_records(Path(settings.out_dir) / "episodes.jsonl")
    return wall, summary, {k: episode_result(r) for k, r in records.items()}


def serial_figures(summary: dict, records: dict, settings) -> dict[str, dict]:
    """Per planner: compile and run seconds, decisions, decisions/s in the loop, and
    episodes per minute (of its compiled chunks alone, and with its compile)."""
    figures = {}
    for name in settings.planners:
        stats = summary["planners"][name]
        decisions = sum(r["decisions"] for (p, _), r in records.items() if p == name)
        episodes = sum(1 for p, _ in records if p == name)
        run_s, compile_s = stats["run_s"], stats["compile_s"]
        figures[name] = {
            "compile_s": compile_s,
            "run_s": run_s,
            "decisions": decisions,
            "decisions_per_s": decisions / max(run_s, 1e-9),
            "episodes_per_min_run": 60 * episodes / max(run_s, 1e-9),
            "episodes_per_min_with_compile": 60 * episodes / max(run_s + compile_s, 1e-9),
        }
    return figures


def profile(settings, planner: str, classifiers, world_config) -> dict[str, float]:
    """Per-step cost of the closed loop's parts for `planner` (see the module doc)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from cidjax.evaluation.runner import RESET_SALT, chunk_program, episode_key, episode_seed
    from cidjax.interface import LANE_KEEP_AGENT, as_agent
    from cidjax.planning import make_agent, make_planner
    from cidjax.world import env
    from cidjax.world import loop as world_loop
    from cidjax.world import scenarios as world_scenarios

    episodes = list(range(settings.batch_size))  # part 1's batch: its programs are reused
    seeds = [episode_seed(settings.seed, e) for e in episodes]
    scenario = world_scenarios.sample_suite(settings.suite, seeds, world_config)
    keys = jnp.stack([episode_key(settings.seed, e) for e in episodes])
    reset_keys = jax.vmap(lambda k: jax.random.fold_in(k, RESET_SALT))(keys)
    n = settings.chunk_steps

    def loop_cost(agent, sample_states: bool = False):
        """Run the episodes to their end: (seconds per alive step, alive steps,
        [(key, agent state, observation)] of each running episode at every chunk's start
        when asked)."""
        states = world_loop.start_batch(reset_keys, scenario, agent, world_config)
        first_keys = world_loop.step_keys(keys, 0, n)
        run, _ = chunk_program(first_keys, states, agent, world_config, settings.batch_mode)
        seconds, alive, samples, step = 0.0, 0, [], 0
        while step < world_config.max_steps:
            if sample_states:
                for i in range(len(episodes)):
                    one = jax.tree.map(lambda a, i=i: a[i], states)
                    if not bool(one.world.done):
                        k = jax.random.fold_in(keys[i], step)
                        samples.append((k, one.agent, env.observe(one.world)))
            start = time.perf_counter()
            states, frames = run(world_loop.step_keys(keys, step, n), states, agent)
            done = np.asarray(states.world.done)
            seconds += time.perf_counter() - start
            alive += int(np.asarray(frames.alive).sum())
            step += n
            if done.all():
                break
        return seconds / max(alive, 1), alive, samples

    def agent_of(name: str):
        return make_agent(
            make_planner(name, **settings.overrides_for(name)),
            classifiers,
            num_vehicles=world_config.max_vehicles,
        )

    world_s, _, _ = loop_cost(as_agent(LANE_KEEP_AGENT))
    inference_s, _, _ = loop_cost(agent_of("max-likelihood"))
    agent = agent_of(planner)
    loop_s, alive, samples = loop_cost(agent, sample_states=True)
    act = jax.jit(agent.act)
    jax.block_until_ready(act(*samples[0]))  # compile
    times = []
    for sample in samples:
        start = time.perf_counter()
        jax.block_until_ready(act(*sample))
        times.append(time.perf_counter() - start)
    decision = float(np.mean(times))
    return {
        "planner": planner,
        "episodes": len(episodes),
        "alive_steps": alive,
        "world_step_ms": 1000 * world_s,
        "world_and_inference_step_ms": 1000 * inference_s,
        "loop_step_ms": 1000 * loop_s,
        "decision_ms_mean": 1000 * decision,
        "decision_ms_median": 1000 * float(np.median(times)),
        "decision_samples": len(samples),
        "loop_over_decision": loop_s / decision,
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if not args.cache:
        os.environ["CIDJAX_COMPILE_CACHE"] = "off"
    from cidjax import compile_cache

    compile_cache.enable()
    from cidjax.evaluation.executor import ExecutorSpec, available_cores
    from cidjax.inference.online import load_default_classifiers
    from cidjax.world.config import default_world_config

    workers = args.workers or available_cores()
    results: dict = {"load_average_start": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        settings = settings_of(args, str(Path(tmp) / "serial"))
        print(
            f"{settings.suite}: {len(settings.planners)} planners x {settings.episodes} episodes,"
            f" batch {settings.batch_size}, cache {'on' if args.cache else 'off'}",
            flush=True,
        )
        serial_wall, summary, serial_records = timed_evaluate(settings, ExecutorSpec("serial"))
        figures = serial_figures(summary, serial_records, settings)
        results["serial"] = {"wall_s": serial_wall, "planners": figures}
        print(f"\n1. serial: {serial_wall:.1f} s wall")
        print(
            f"{'planner':16s} {'compile s':>10s} {'run s':>8s} {'decisions':>10s} "
            f"{'dec/s':>8s} {'ep/min':>8s} {'ep/min+c':>9s}"
        )
        for name, f in figures.items():
            print(
                f"{name:16s} {f['compile_s']:10.1f} {f['run_s']:8.1f} {f['decisions']:10d} "
                f"{f['decisions_per_s']:8.1f} {f['episodes_per_min_run']:8.1f} "
                f"{f['episodes_per_min_with_compile']:9.2f}"
            )
        per_minute = 60 * len(serial_records) / serial_wall
        print(f"episodes per minute (all planners, compiles included): {per_minute:.2f}")

        search = [p for p in settings.planners if p in CID_FAMILY]
        target = args.profile_planner or (search[0] if search else None)
        if target:
            prof = profile(settings, target, load_default_classifiers(), default_world_config())
            results["profile"] = prof
            print(
                f"\n2. profile of {target} ({prof['alive_steps']} steps of {prof['episodes']} "
                "episodes, ms per step):"
            )
            print(f"   world alone (lane keeping)        {prof['world_step_ms']:8.2f}")
            print(
                f"   world + inference (max-likelihood) {prof['world_and_inference_step_ms']:7.2f}"
            )
            print(f"   {target} in the loop{' ' * (22 - len(target))}{prof['loop_step_ms']:8.2f}")
            print(
                f"   its decision alone, jit(act), mean {prof['decision_ms_mean']:7.2f} "
                f"(median {prof['decision_ms_median']:.2f}, {prof['decision_samples']} states)"
            )
            print(f"   loop / decision: {prof['loop_over_decision']:.2f}")

        if not args.no_parallel:
            parallel = dataclasses.replace(settings, out_dir=str(Path(tmp) / "parallel"))
            wall, _, records = timed_evaluate(parallel, ExecutorSpec("local", workers=workers))
            same = records == serial_records
            results["parallel"] = {
                "workers": workers,
                "wall_s": wall,
                "serial_over_parallel": serial_wall / wall,
                "same_records": same,
            }
            print(
                f"\n3. local executor, {workers} workers: {wall:.1f} s wall; serial / parallel "
                f"= {serial_wall / wall:.2f}; records {'EQUAL' if same else 'DIFFER'}"
            )
    results["load_average_end"] = os.getloadavg()
    print(
        f"\nload average (1, 5, 15 min): start {results['load_average_start']}, "
        f"end {results['load_average_end']}"
    )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(results, indent=2))
    return 0 if results.get("parallel", {}).get("same_records", True) else 1


if __name__ == "__main__":
    sys.exit(main())
