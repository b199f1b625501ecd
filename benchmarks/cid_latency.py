"""CID decision latency at the evaluation settings (issue 5 target: median <= 0.25 s).

For 2 and 6 exo-vehicles it measures, after compilation: single decisions
(`jit(planner.act)`, median, 95th percentile and mean over different scenes) and a batch
of 64 decisions on 64 different scenes, both as a lockstep `vmap` (the evaluation's
"vmap" batch mode) and as a `lax.map` (its "map" mode), as time per decision. In the
same run it measures two baselines on the same inputs: `cid-despot` (the same search
without importance sampling) and `max-likelihood` (no search), and prints CID's ratios
to them and to the 0.25 s target.

    .venv/bin/python benchmarks/cid_latency.py                 # configs/planners/cid.yaml
    .venv/bin/python benchmarks/cid_latency.py --decisions 10 --batch-reps 2 --out out/lat.json
    .venv/bin/python benchmarks/cid_latency.py --baselines max-likelihood   # quicker

The machine's load average is printed with the figures: on a shared CPU the numbers are
upper bounds of what an idle machine gives.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from cidjax import planning
from cidjax.planning import PlannerInputs, lockstep_planner
from cidjax.road import make_road
from cidjax.types import STEP_SECONDS
from cidjax.world import Observation
from cidjax.world.loop import EPISODE_AXIS

TARGET_S = 0.25


def make_inputs(num_exo: int, rng: np.random.Generator) -> PlannerInputs:
    """A 2-lane urban scene: the ego at x = 50 m and `num_exo` vehicles within 60 m of it,
    with mixed intent/style beliefs (what the planner sees mid-episode)."""
    v = num_exo + 1
    road = make_road(2, lane_width=3.0, length=700.0, speed_limit=13.0, dest_lane=0)
    x = np.concatenate([[50.0], 50.0 + rng.uniform(-30.0, 60.0, num_exo)]).astype(np.float32)
    lanes = np.concatenate([[0], rng.integers(0, 2, num_exo)])
    y = ((lanes + 0.5) * 3.0 + np.concatenate([[0.0], rng.normal(0, 0.2, num_exo)])).astype(
        np.float32
    )
    speed = np.concatenate([[10.0], rng.uniform(4.0, 12.0, num_exo)]).astype(np.float32)
    back = np.arange(3, -1, -1, dtype=np.float32)[:, None] * STEP_SECONDS
    intents = rng.dirichlet([6.0, 1.0, 1.0], v).astype(np.float32)
    styles = rng.dirichlet([3.0, 1.0, 1.0, 1.0], v).astype(np.float32)
    obs = Observation.of_vehicles(road, x, y, speed, time_s=10.0, ego_target_lane=0)
    return PlannerInputs(
        obs=obs,
        history_x=jnp.asarray(x[None] - back * speed[None]),
        history_y=jnp.asarray(np.broadcast_to(y, (4, v)).copy()),
        history_valid=jnp.ones((4, v), bool),
        intent_probs=jnp.asarray(intents),
        style_probs=jnp.asarray(styles),
    )


def _timed(fn, args_list) -> list[float]:
    times = []
    for args in args_list:
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return times


def measure(planner, batch_inputs, decisions: int, batch_reps: int, seed: int) -> dict:
    """Compile time and latency of single decisions and of a batch (seconds).

    Single decision i decides scene i % B of the batch's B scenes (a search's cost
    depends on the scene: 1 to 50 expansions), so the single and batched figures cover
    the same scenes. The batch is timed both ways the evaluation can run it: "lockstep"
    (`vmap`, the searches in lockstep) and "map" (`lax.map`, one after another).
    """
    single = jax.jit(planner.act)
    lockstep = lockstep_planner(planner, EPISODE_AXIS)
    batched = {
        "lockstep": jax.jit(jax.vmap(lockstep.act, in_axes=(0, None, 0), axis_name=EPISODE_AXIS)),
        "map": jax.jit(lambda k, st, b: jax.lax.map(lambda a: planner.act(a[0], st, a[1]), (k, b))),
    }
    key = jax.random.key(seed)
    batch = jax.tree.leaves(batch_inputs)[0].shape[0]
    scene = lambda i: jax.tree.map(lambda x: x[i % batch], batch_inputs)  # noqa: E731
    start = time.perf_counter()
    single_c = single.lower(key, (), scene(0)).compile()
    figures = {"compile_single_s": time.perf_counter() - start}
    jax.block_until_ready(single_c(key, (), scene(0)))  # warm-up
    one = _timed(
        single_c, [(jax.random.fold_in(key, i), (), scene(i)) for i in range(1, decisions + 1)]
    )
    figures["single_median_s"] = float(np.median(one))
    figures["single_p95_s"] = float(np.percentile(one, 95))
    figures["single_mean_s"] = float(np.mean(one))
    keys = jax.random.split(key, batch)
    for mode, fn in batched.items():
        start = time.perf_counter()
        compiled = fn.lower(keys, (), batch_inputs).compile()
        figures[f"compile_{mode}_s"] = time.perf_counter() - start
        many = _timed(
            compiled,
            [
                (jax.random.split(jax.random.fold_in(key, 10_000 + i), batch), (), batch_inputs)
                for i in range(batch_reps)
            ],
        )
        figures[f"{mode}_median_s"] = float(np.median(many))
        figures[f"{mode}_per_decision_s"] = float(np.median(many)) / batch
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="cid", help="planner config name or YAML path")
    parser.add_argument("--exo", type=int, nargs="+", default=[2, 6], help="exo-vehicle counts")
    parser.add_argument("--decisions", type=int, default=20, help="timed single decisions")
    parser.add_argument("--batch", type=int, default=64, help="decisions per batched call")
    parser.add_argument("--batch-reps", type=int, default=3, help="timed batched calls")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--baselines",
        nargs="*",
        default=["cid-despot", "max-likelihood"],
        choices=["cid-despot", "max-likelihood"],
        help="planners timed on the same inputs for the ratios (none: CID only)",
    )
    parser.add_argument("--out", type=Path, default=None, help="write the figures as JSON")
    args = parser.parse_args(argv)
    for name in ("decisions", "batch", "batch_reps"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if any(n < 1 for n in args.exo):
        raise ValueError(f"--exo counts must be >= 1, got {args.exo}")

    from cidjax.cid import load_config

    config = load_config(args.config)
    planners = {"cid": planning.make_planner("cid", config=config)}
    for name in args.baselines:
        planners[name] = planning.make_planner(name, config=config)
    print(
        f"jax {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} CPUs visible, "
        f"load average {os.getloadavg()[0]:.1f} at start; K={config.search.num_scenarios}, "
        f"depth={config.depth} ({config.depth * STEP_SECONDS:.2f} s), "
        f"trials={config.search.num_trials}, nodes={config.search.num_nodes}, "
        f"rollout={config.search.max_policy_sim_len}, IS={config.use_importance}"
    )
    results = {}
    jobs = [(n, name) for n in args.exo for name in planners]
    for num_exo, name in tqdm(jobs, desc="planners", file=sys.stderr):
        rng = np.random.default_rng(args.seed + num_exo)
        batch_list = [make_inputs(num_exo, rng) for _ in range(args.batch)]
        batch_inputs = jax.tree.map(lambda *xs: jnp.stack(xs), *batch_list)
        planning.validate_inputs(batch_inputs)
        figures = measure(planners[name], batch_inputs, args.decisions, args.batch_reps, args.seed)
        figures["load_average"] = os.getloadavg()[0]
        results[f"{name}/exo{num_exo}"] = figures

    print(
        f"\n{'planner':16s} {'exo':>3s} {'compile 1':>9s} {'median 1':>9s} {'p95 1':>8s} "
        f"{'mean 1':>8s} {'lockstep/dec.':>13s} {'map/dec.':>9s} {'load':>5s}"
    )
    for key, f in results.items():
        name, exo = key.split("/exo")
        print(
            f"{name:16s} {exo:>3s} {f['compile_single_s']:8.1f}s {f['single_median_s']:8.3f}s "
            f"{f['single_p95_s']:7.3f}s {f['single_mean_s']:7.3f}s "
            f"{f['lockstep_per_decision_s']:12.3f}s {f['map_per_decision_s']:8.3f}s "
            f"{f['load_average']:5.1f}"
        )
    print(
        f"(a batch of {args.batch} different scenes per call; per decision = call time / "
        f"{args.batch}; compile times in the JSON)"
    )
    print()
    for num_exo in args.exo:
        cid = results[f"cid/exo{num_exo}"]
        line = (
            f"exo={num_exo}: CID median / 0.25 s target = "
            f"{cid['single_median_s'] / TARGET_S:.2f} "
            f"({'meets' if cid['single_median_s'] <= TARGET_S else 'misses'} the target)"
        )
        for base in ("cid-despot", "max-likelihood"):
            if f"{base}/exo{num_exo}" in results:
                ratio = cid["single_median_s"] / results[f"{base}/exo{num_exo}"]["single_median_s"]
                line += f"; CID / {base} = {ratio:.2f}"
        print(line)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=args.out.parent, delete=False) as handle:
            json.dump({"config": str(args.config), "results": results}, handle, indent=2)
        os.replace(handle.name, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
