"""World steps per second at several batch sizes (jitted lax.scan rollout, vmapped).

For each batch size B the script compiles `cidjax.world.rollout_batch` for B episodes
of `--steps` steps (compile time reported separately), runs it `--repeats` times and
reports the best wall time, world steps per second (B x steps / time) and the
per-episode throughput ratio against batch 1 measured in the same run.

    python benchmarks/world_steps.py                 # batches 1, 64, 1024
    python benchmarks/world_steps.py --batches 1 64 --steps 100

Episodes come from `--scenario` (default adversarial); batches above 64 tile 64 sampled
episodes with distinct keys (host sampling is not what is measured).
"""

from __future__ import annotations

import argparse
import functools
import json
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--steps", type=int, default=200, help="steps per episode (0.25 s)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default="adversarial")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="rollout_batch chunk_size (e.g. 64 on a CPU; default: one vmap over the batch)",
    )
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    if any(b < 1 for b in args.batches) or args.steps < 1 or args.repeats < 1:
        raise SystemExit("batches, steps and repeats must be >= 1")

    import jax
    import jax.numpy as jnp

    import cidjax.world as world
    from cidjax.world import scenarios
    from cidjax.world.config import default_world_config

    config = default_world_config()
    base = scenarios.sample_suite(args.scenario, range(args.seed, args.seed + 64), config)
    print(
        f"device: {jax.devices()[0]} | scenario {args.scenario} | {args.steps} steps/episode "
        f"| V={config.max_vehicles}, {config.substeps} sub-steps"
    )
    rows = []
    for batch in args.batches:
        reps = -(-batch // 64)
        suite = jax.tree.map(lambda a, r=reps, b=batch: jnp.concatenate([a] * r)[:b], base)
        keys = jax.random.split(jax.random.PRNGKey(args.seed), batch)
        t0 = time.perf_counter()
        run = functools.partial(
            world.rollout_batch, config=config, num_steps=args.steps, chunk_size=args.chunk
        )
        compiled = jax.jit(run).lower(keys, suite).compile()
        compile_s = time.perf_counter() - t0
        best = float("inf")
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(keys, suite).x)
            best = min(best, time.perf_counter() - t0)
        rows.append(
            {
                "batch": batch,
                "compile_s": compile_s,
                "run_s": best,
                "steps_per_s": batch * args.steps / best,
                "episode_steps_per_s": args.steps / best,
            }
        )
    base_rate = next((r["steps_per_s"] for r in rows if r["batch"] == 1), rows[0]["steps_per_s"])
    base_batch = 1 if any(r["batch"] == 1 for r in rows) else rows[0]["batch"]
    print(
        f"{'batch':>6} {'compile s':>10} {'run s':>8} {'world steps/s':>14} "
        f"{'x per-episode throughput vs batch ' + str(base_batch):>36}"
    )
    for r in rows:
        r["ratio_vs_batch1"] = r["steps_per_s"] / base_rate
        print(
            f"{r['batch']:>6} {r['compile_s']:>10.1f} {r['run_s']:>8.3f} "
            f"{r['steps_per_s']:>14.0f} {r['ratio_vs_batch1']:>36.1f}"
        )
    if args.json:
        with open(args.json, "w") as handle:
            json.dump({"device": str(jax.devices()[0]), "rows": rows}, handle, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
