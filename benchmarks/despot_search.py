"""Speed of the DESPOT search on RockSample(7, 8): batch 1 against a vmapped batch.

Prints, separately: compile time, wall time per call, trials per second and scenario-steps
per second (every simulated step of a scenario: expansions, rollouts, replays) for one
search at a time and for a batch of B independent searches (default 64) in one call, and
the ratio of the batch's scenario-steps per second to batch 1's (target: >= 10).

`--wide 4,16` also times ONE search with 4K and 16K scenarios. A batch of B searches does
B times the work of one; the throughput of a single search that is B times as wide is
what a natively batched search (every operation over [B, ...]) could reach at best on
this hardware, so these rows tell whether the 10x target is reachable here at all.

    .venv/bin/python benchmarks/despot_search.py [--trials 20] [--batch 64] [--repeats 3] [--vmap]
        [--wide 4,16] [--cpus 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np

from cidjax.despot import SearchParams, sample_scenarios, search, search_batch
from cidjax.despot.problems import get_problem


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", default="rocksample-7-8")
    parser.add_argument("--scenarios", type=int, default=500)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--nodes", type=int, default=8192)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--vmap", action="store_true", help="also time the vmapped batch")
    parser.add_argument(
        "--wide", default="", help="comma-separated factors m: also time one search with m*K"
    )
    parser.add_argument("--cpus", type=int, default=None, help="pin to this many CPUs")
    args = parser.parse_args()
    wide = [int(m) for m in args.wide.split(",") if m.strip()]
    if any(m < 2 for m in wide):
        parser.error(f"--wide factors must be integers >= 2, got {args.wide!r}")
    if args.cpus is not None:
        from cidjax.commands.pomdp_bench import pin_cpus

        print(f"CPUs: {pin_cpus(args.cpus)}")

    problem = get_problem(args.problem)
    model = problem.model
    k = args.scenarios
    params = SearchParams(
        num_scenarios=k, max_depth=90, num_nodes=args.nodes, num_trials=args.trials
    )
    root = jax.random.PRNGKey(args.seed)
    keys = jax.random.split(root, args.batch)

    def make(key):
        k1, k2, k3 = jax.random.split(key, 3)
        belief = problem.initial_belief(problem.sample_state(k1))
        states, weights = sample_scenarios(k2, belief, k)
        return k3, states, weights

    s_keys, states, weights = jax.jit(jax.vmap(make))(keys)
    mp = problem.params
    one = jax.jit(lambda kk, st, w: search(kk, model, params, mp, st, w))
    many = jax.jit(lambda kk, st, w: search_batch(kk, model, params, mp, st, w))
    many_vmap = jax.jit(
        lambda kk, st, w: search_batch(kk, model, params, mp, st, w, vectorize=True)
    )

    def timed(fn, *xs):
        t0 = time.perf_counter()
        out = fn(*xs)
        jax.block_until_ready(out.action)
        return out, time.perf_counter() - t0

    take = lambda i: jax.tree_util.tree_map(lambda x: x[i], (s_keys, states, weights))  # noqa: E731
    _, compile_1 = timed(one, *take(0))
    _, compile_b = timed(many, s_keys, states, weights)
    if args.vmap:
        _, compile_v = timed(many_vmap, s_keys, states, weights)

    rows = []
    for label, fn, argsets in (
        ("batch 1", one, [take(i % args.batch) for i in range(args.repeats)]),
        (f"batch {args.batch} (lax.map)", many, [(s_keys, states, weights)] * args.repeats),
    ) + (
        ((f"batch {args.batch} (vmap)", many_vmap, [(s_keys, states, weights)]),)
        if args.vmap
        else ()
    ):
        wall = steps = trials = 0.0
        calls = 0
        for xs in argsets:
            out, dt = timed(fn, *xs)
            wall += dt
            steps += float(np.sum(np.asarray(out.scenario_steps, np.float64)))
            trials += float(np.sum(np.asarray(out.num_trials)))
            calls += 1
        rows.append((label, wall / calls, steps / wall, trials / wall))

    wide_rows = []
    for m in wide:
        wide_params = dataclasses.replace(params, num_scenarios=m * k)
        key_m, k_state, k_scen = jax.random.split(jax.random.fold_in(root, m), 3)
        belief = problem.initial_belief(problem.sample_state(k_state))
        st_m, w_m = sample_scenarios(k_scen, belief, m * k)
        wide_fn = jax.jit(lambda kk, st, w, p=wide_params: search(kk, model, p, mp, st, w))
        _, compile_m = timed(wide_fn, key_m, st_m, w_m)
        wall = steps = 0.0
        for _ in range(args.repeats):
            out, dt = timed(wide_fn, key_m, st_m, w_m)
            wall += dt
            steps += float(out.scenario_steps)
        wide_rows.append((m, compile_m, wall / args.repeats, steps / wall))

    print(f"{args.problem}: K={k}, {args.trials} trials per search, N={args.nodes} nodes")
    print(f"compile: batch 1 {compile_1:.1f} s, batch {args.batch} (lax.map) {compile_b:.1f} s")
    if args.vmap:
        print(f"compile: batch {args.batch} (vmap) {compile_v:.1f} s")
    for label, per_call, sps, tps in rows:
        print(
            f"{label:>22}: {per_call * 1e3:9.1f} ms per call, {sps:10.3e} scenario-steps/s, "
            f"{tps:8.1f} trials/s"
        )
    for label, _, sps, _ in rows[1:]:
        ratio = sps / rows[0][2]
        print(f"{label} / batch 1 scenario-steps per second: {ratio:.2f}x (target >= 10x)")
    for m, compile_m, per_call, sps in wide_rows:
        print(
            f"one search, K={m * k} ({m}x wide): compile {compile_m:.1f} s, "
            f"{per_call * 1e3:.1f} ms per call, {sps:.3e} scenario-steps/s = "
            f"{sps / rows[0][2]:.2f}x batch 1 (the ceiling of a native batch of {m})"
        )
    print(f"devices: {jax.devices()}")


if __name__ == "__main__":
    main()
