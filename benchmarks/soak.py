"""Soak: many world episodes and CID decisions, checked for NaN/inf, garbage and leaks.

Three parts, each batched and jitted once:

1. World: `--world-episodes` full-length episodes (up to the time limit) spread evenly
   over every suite of `cidjax evaluate`, run by `cidjax.world.loop.rollout_batch`
   with a random-lane-change ego (80 % lane keep, the default speed rule). Every record
   is checked: all floats finite, an outcome other than RUNNING, the COLLISION outcome
   iff an ego collision row, valid vehicles on the road laterally.
2. CID: `--cid-decisions` decisions of the CID planner (`configs/planners/cid.yaml`) on
   random valid observations and beliefs (1-3 lanes, up to 8 exo-vehicles, some slots
   absent, Dirichlet beliefs; `random_inputs`). Every output is checked: the action
   legal for the road, the command and every info array finite (bounds of legal
   actions), the root bounds ordered unless regularisation pruned the root (its upper
   bound is then the default policy's value, and DESPOT's backup may raise the lower
   bound above it; the figures count those roots).
3. Capacity: `--capacity-decisions` decisions of the same planner with a tree of
   `--capacity-nodes` belief nodes, so that the search runs out of nodes: the search's
   `capacity_exhausted` flag must be set (in at least one search; the figures count
   them) and every output must pass the same checks. A search whose root did not fit
   acts by the default policy (DESPOT's rule); the figures count the expanded searches
   whose action is the best by the root's lower bounds (`check_decisions`).

The resident set size (`/proc/self/status` VmRSS) is sampled after every batch; after a
warm-up (one full batch of each part and suite, all programs compiled) it may grow at most
`--max-rss-growth` (5 %) over the warm-up's highest sample. Exit status 1 when any
check fails.

    nice -n 5 python benchmarks/soak.py --seed 0            # 10,000 episodes, 2,000 decisions
    python benchmarks/soak.py --quick                       # a minute or two
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.evaluation.runner import SUITES  # every suite of `cidjax evaluate`

KEEP_PROBABILITY = 0.8
"""P(LANE_KEEP) of the random ego; the rest is split between the two lane changes."""

NUM_VEHICLES = 9
"""V of the random CID observations (the ego + 8 exo slots; the planner keeps 6)."""


@dataclasses.dataclass(frozen=True)
class Sizes:
    """How much the soak runs (episodes, decisions) and in what batches."""

    world_episodes: int = 10_000
    world_batch: int = 256
    world_chunk: int = 64
    cid_decisions: int = 2_000
    cid_batch: int = 20
    capacity_decisions: int = 200
    capacity_nodes: int = 16


QUICK = Sizes(
    world_episodes=140,
    world_batch=20,
    world_chunk=20,
    cid_decisions=40,
    cid_batch=20,
    capacity_decisions=20,
    capacity_nodes=16,
)
"""`--quick`: every suite and every check, in a minute or two on one core."""


def _print(message: str) -> None:
    print(message, flush=True)


def rss_mb() -> float:
    """The process's resident set size now, MB (Linux `/proc/self/status`)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("VmRSS not in /proc/self/status")


@dataclasses.dataclass
class Monitor:
    """RSS samples (MB, one per batch) and the failed checks of a soak."""

    samples: list[float] = dataclasses.field(default_factory=list)
    baseline_mb: float | None = None
    failures: list[str] = dataclasses.field(default_factory=list)

    def sample(self) -> None:
        self.samples.append(rss_mb())

    def check(self, ok: bool, message: str) -> None:
        if not ok and len(self.failures) < 50:
            self.failures.append(message)

    def growth(self) -> float:
        """Largest RSS after the warm-up over the RSS at its end, minus 1 (0.05 = 5 %)."""
        if self.baseline_mb is None or not self.samples:
            return 0.0
        return max(self.samples) / self.baseline_mb - 1.0


# ------------------------------------------------------------------------------ world


def random_ego(key: jax.Array, obs: Any) -> Any:
    """A `policy_fn(key, obs)`: LANE_KEEP with `KEEP_PROBABILITY`, else a lane change."""
    from cidjax.interface import EgoCommand

    del obs
    p_change = 0.5 * (1.0 - KEEP_PROBABILITY)
    action = jax.random.choice(
        key, 3, p=jnp.array([KEEP_PROBABILITY, p_change, p_change], jnp.float32)
    )
    return EgoCommand.lane(action)


def check_world_batch(
    record: Any, monitor: Monitor, where: str, finished: bool = True
) -> dict[str, int]:
    """Check a host `EpisodeRecord` batch [B, T, ...] (`finished`: run up to the time
    limit, so no episode may still be RUNNING); returns its outcome counts."""
    from cidjax.world.types import Outcome

    for path, leaf in jax.tree_util.tree_leaves_with_path(record):
        leaf = np.asarray(leaf)
        if np.issubdtype(leaf.dtype, np.floating):
            bad = int(np.sum(~np.isfinite(leaf)))
            monitor.check(bad == 0, f"{where}: {bad} non-finite in {jax.tree_util.keystr(path)}")
    outcome = np.asarray(record.outcome)
    monitor.check(
        not finished or bool(np.all(outcome != Outcome.RUNNING)),
        f"{where}: an episode still RUNNING at the time limit",
    )
    collided = np.asarray(record.ego_collision).any(axis=1)
    monitor.check(
        bool(np.array_equal(outcome == Outcome.COLLISION, collided)),
        f"{where}: COLLISION outcomes disagree with the ego_collision rows",
    )
    top = (np.asarray(record.road.num_lanes) * np.asarray(record.road.lane_width))[:, None, None]
    half = 0.5 * np.asarray(record.width)[:, None, :]
    y = np.asarray(record.y)
    off = np.asarray(record.valid) & ((y < -half) | (y > top + half))
    monitor.check(not off.any(), f"{where}: {int(off.sum())} vehicle rows off the road")
    return {o.name.lower(): int(np.sum(outcome == o)) for o in Outcome}


def world_soak(
    seed: int,
    sizes: Sizes,
    monitor: Monitor,
    log: Callable[[str], None] = _print,
    suites: tuple[str, ...] = SUITES,
    num_steps: int | None = None,
) -> dict[str, Any]:
    """Run `sizes.world_episodes` episodes of `num_steps` steps (default: up to the time
    limit) spread over `suites` (random ego); returns the figures (outcome counts per
    suite, wall seconds)."""
    from cidjax.world import loop, scenarios
    from cidjax.world.config import default_world_config

    config = default_world_config()
    steps = config.max_steps if num_steps is None else num_steps
    per_suite = math.ceil(sizes.world_episodes / len(suites))
    batches = math.ceil(per_suite / sizes.world_batch)
    outcomes: dict[str, dict[str, int]] = {}
    t0 = time.perf_counter()
    compile_s = 0.0
    episodes = 0
    for b in range(batches):
        for s, suite in enumerate(suites):
            first = b * sizes.world_batch
            ids = [s * 1_000_000 + first + i for i in range(sizes.world_batch)]
            ids = [i if i - s * 1_000_000 < per_suite else ids[0] for i in ids]  # one shape
            params = scenarios.sample_suite(suite, [seed * 10_000_019 + i for i in ids], config)
            keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(
                jax.random.PRNGKey(seed), jnp.asarray(ids, jnp.uint32)
            )
            t1 = time.perf_counter()
            record = loop.rollout_batch(
                keys, params, config, random_ego, num_steps=steps, chunk_size=sizes.world_chunk
            )
            record = jax.device_get(record)
            if b == 0 and s == 0:
                compile_s = time.perf_counter() - t1
            real = min(sizes.world_batch, per_suite - first)
            record = jax.tree.map(lambda a, n=real: a[:n], record)
            counts = check_world_batch(
                record, monitor, f"world {suite} batch {b}", finished=num_steps is None
            )
            total = outcomes.setdefault(suite, dict.fromkeys(counts, 0))
            for k, v in counts.items():
                total[k] += v
            episodes += real
            del record
            monitor.sample()
        log(f"world: {episodes} episodes, RSS {monitor.samples[-1]:.0f} MB")
    wall = time.perf_counter() - t0
    return {
        "episodes": episodes,
        "steps_per_episode": steps,
        "episode_steps": episodes * steps,
        "wall_s": round(wall, 1),
        "first_batch_s": round(compile_s, 1),
        "outcomes": outcomes,
    }


# ------------------------------------------------------------------------------ CID


def make_roads(rng: np.random.Generator, count: int) -> Any:
    """`count` roads (1-3 lanes, some with a lane that ends early), stacked [count]."""
    from cidjax.road import make_road

    roads = []
    for _ in range(count):
        n = int(rng.integers(1, 4))
        length = float(rng.uniform(300.0, 800.0))
        ends = [length] * n
        if n > 1 and rng.random() < 0.3:
            ends[n - 1] = float(rng.uniform(0.3, 0.8) * length)  # the leftmost lane ends
        roads.append(
            make_road(
                n,
                length=length,
                speed_limit=float(rng.uniform(8.0, 16.0)),
                lane_end_x=ends,
                dest_lane=int(rng.integers(0, 1 if ends[-1] < length else n)),
            )
        )
    return jax.tree.map(lambda *a: jnp.stack(a), *roads)


def random_inputs(key: jax.Array, road: Any, num_vehicles: int = NUM_VEHICLES) -> Any:
    """Random valid `PlannerInputs` on `road` (unbatched; V = `num_vehicles`).

    The ego at x in [0.05, 0.9] of the road in one of its lanes, 0-14 m/s; each exo slot
    present with p = 0.8, 50 m behind to 60 m ahead in any lane, 0-14 m/s, up to 0.8 m
    off its lane centre; a 4-pose history at constant speed with a lateral swing of up
    to 0.5 m; intent and style beliefs drawn from Dirichlet(0.5).
    """
    from cidjax import road as road_lib
    from cidjax.interface import Observation
    from cidjax.planning import PlannerInputs
    from cidjax.types import STEP_SECONDS

    v = num_vehicles
    ks = jax.random.split(key, 9)
    ego_x = jax.random.uniform(ks[1], (), minval=0.05, maxval=0.9) * road.length
    dx = jax.random.uniform(ks[2], (v,), minval=-50.0, maxval=60.0).at[0].set(0.0)
    x = jnp.clip(ego_x + dx, 1.0, road.length - 1.0)
    lanes = jax.random.randint(ks[0], (v,), 0, road.num_lanes)
    # Only the leftmost lane may end (`make_roads`): past its end, the lane to its right.
    lanes = jnp.where(road_lib.lane_exists(road, lanes, x), lanes, lanes - 1)
    offset = jax.random.uniform(ks[3], (v,), minval=-0.8, maxval=0.8)
    y = (lanes + 0.5) * road.lane_width + offset
    speed = jax.random.uniform(ks[4], (v,), minval=0.0, maxval=14.0)
    valid = (jax.random.uniform(ks[5], (v,)) < 0.8).at[0].set(True)
    obs = Observation.of_vehicles(road, x, y, speed, valid)
    back = jnp.arange(3, -1, -1, dtype=jnp.float32)[:, None] * STEP_SECONDS
    swing = jax.random.uniform(ks[6], (v,), maxval=0.5).at[0].set(0.0)
    wiggle = jnp.array([1.0, -1.0, 1.0, 0.0], jnp.float32)[:, None] * swing[None]
    return PlannerInputs(
        obs=obs,
        history_x=x[None] - back * speed[None],
        history_y=y[None] + wiggle,
        history_valid=jnp.broadcast_to(valid, (4, v)),
        intent_probs=jax.random.dirichlet(ks[7], jnp.full(3, 0.5), (v,)).astype(jnp.float32),
        style_probs=jax.random.dirichlet(ks[8], jnp.full(4, 0.5), (v,)).astype(jnp.float32),
    )


def legal_actions(planner: Any, inputs: Any) -> jax.Array:
    """bool[3]: the actions the CID model allows the ego of `inputs`
    (`cid.model.legal_actions` on the root the planner builds)."""
    from cidjax.cid import belief as belief_lib
    from cidjax.cid import model as cid_model

    config = planner.config
    params = belief_lib.make_params(config, inputs, inputs.style_probs)
    zeros = jnp.zeros(inputs.obs.x.shape, jnp.int32)
    root = belief_lib.root_state(inputs, params, zeros, zeros)
    return cid_model.legal_actions(config, params, root)


def _decide_one(planner: Any, key: jax.Array, road: Any):
    k_in, k_act = jax.random.split(key)
    inputs = random_inputs(k_in, road)
    command, _, info = planner.act(k_act, planner.init(road), inputs)
    return command, info, legal_actions(planner, inputs)


@jax.jit
def decide(planner: Any, keys: jax.Array, roads: Any):
    """`(command, info, legal bool[B, 3])`: one decision of `planner` (a pytree `CIDPlanner`,
    traced: planners that differ only in their traced leaves share the program) on
    `random_inputs` per key, `lax.map` over the batch `keys [B]`, `roads [B]`."""
    return jax.lax.map(lambda args: _decide_one(planner, *args), (keys, roads))


def check_decisions(out: Any, monitor: Monitor, where: str, margin: float) -> dict[str, int]:
    """Check a batch of decisions (host arrays); returns counts.

    A search whose root could not be expanded (its first expansion did not fit the tree:
    `num_expansions == 0`) has no action bounds (-inf) and acts by the model's default
    policy, DESPOT's rule; every other search must have finite bounds for every legal
    action. `best_by_bounds` counts the expanded searches whose action is the best
    legal action by the root's lower bounds after the planner's lane-keep hysteresis
    (the search also keeps the default policy's action when its value is higher).
    """
    from cidjax.cid.planners import keep_lane_unless_better

    command, info, legal = jax.tree.map(np.asarray, out)
    action = command.action
    rows = np.arange(action.shape[0])
    monitor.check(bool(np.all((action >= 0) & (action < 3))), f"{where}: action out of range")
    monitor.check(bool(np.all(legal[rows, action])), f"{where}: an illegal action chosen")
    monitor.check(bool(np.all(action == info["action"])), f"{where}: command != info action")
    monitor.check(bool(np.all(np.isfinite(command.speed_value))), f"{where}: non-finite speed")
    monitor.check(bool(np.all(command.speed_value >= 0.0)), f"{where}: negative speed value")
    expanded = info["num_expansions"] > 0
    for name in ("q_lower", "q_upper"):
        finite = np.isfinite(info[name]) | ~legal | ~expanded[:, None]
        monitor.check(bool(finite.all()), f"{where}: non-finite {name} of a legal action")
    for name in ("target_speed", "weight_sum"):
        monitor.check(bool(np.all(np.isfinite(info[name]))), f"{where}: non-finite {name}")
    for name in ("root_lower", "root_upper", "root_default"):
        monitor.check(bool(np.all(np.isfinite(info[name]))), f"{where}: non-finite {name}")
    tol = 1e-3 * (1.0 + np.abs(info["root_upper"]))
    pruned = info["root_upper"] == info["root_default"]
    monitor.check(
        bool(np.all((info["root_lower"] <= info["root_upper"] + tol) | pruned)),
        f"{where}: root lower bound above the upper bound of a root not pruned",
    )
    best = np.argmax(np.where(legal, info["q_lower"], -np.inf), axis=1).astype(np.int32)
    expected = np.asarray(
        jax.vmap(keep_lane_unless_better, in_axes=(0, 0, None))(best, info["q_lower"], margin)
    )
    exhausted = info["capacity_exhausted"]
    return {
        "decisions": int(action.shape[0]),
        "capacity_exhausted": int(exhausted.sum()),
        "root_expanded": int(expanded.sum()),
        "best_by_bounds": int(np.sum(expanded & (expected == action))),
        "root_upper_at_default": int(np.sum(expanded & pruned)),
        "lower_above_upper_at_default": int(
            np.sum(pruned & (info["root_lower"] > info["root_upper"]))
        ),
    }


def cid_soak(
    seed: int,
    decisions: int,
    batch: int,
    monitor: Monitor,
    capacity_nodes: int | None = None,
    log: Callable[[str], None] = _print,
    overrides: tuple[tuple[str, Any], ...] = (),
) -> dict[str, Any]:
    """`decisions` CID decisions on random inputs (`capacity_nodes` belief nodes, or the
    config's; `overrides` of `configs/planners/cid.yaml`); figures and counts."""
    from cidjax.planning import make_planner

    settings = dict(overrides)
    if capacity_nodes is not None:
        settings["max_nodes"] = capacity_nodes
    planner = make_planner("cid", **settings)
    rng = np.random.default_rng([seed, 1 if capacity_nodes is None else 2])
    base = jax.random.fold_in(jax.random.PRNGKey(seed), 7 if capacity_nodes is None else 11)
    where = "cid" if capacity_nodes is None else f"cid ({capacity_nodes} nodes)"
    counts = dict.fromkeys(
        (
            "decisions",
            "capacity_exhausted",
            "root_expanded",
            "best_by_bounds",
            "root_upper_at_default",
            "lower_above_upper_at_default",
        ),
        0,
    )
    actions = np.zeros(3, np.int64)
    t0 = time.perf_counter()
    first_s = 0.0
    for b in range(math.ceil(decisions / batch)):
        keys = jax.random.split(jax.random.fold_in(base, b), batch)
        roads = make_roads(rng, batch)
        t1 = time.perf_counter()
        out = jax.device_get(decide(planner, keys, roads))
        if b == 0:
            first_s = time.perf_counter() - t1
        n = min(batch, decisions - b * batch)
        out = jax.tree.map(lambda a, n=n: a[:n], out)
        got = check_decisions(out, monitor, f"{where} batch {b}", planner.config.lane_change_margin)
        for k in counts:
            counts[k] += got[k]
        actions += np.bincount(np.asarray(out[0].action), minlength=3)
        monitor.sample()
        log(f"{where}: {counts['decisions']} decisions, RSS {monitor.samples[-1]:.0f} MB")
    wall = time.perf_counter() - t0
    return {
        **counts,
        "max_nodes": planner.config.search.num_nodes,
        "actions": {"keep": int(actions[0]), "left": int(actions[1]), "right": int(actions[2])},
        "wall_s": round(wall, 1),
        "first_batch_s": round(first_s, 1),
    }


# ------------------------------------------------------------------------------ all


def warm_up(
    seed: int,
    sizes: Sizes,
    monitor: Monitor,
    overrides: tuple[tuple[str, Any], ...] = (),
    num_steps: int | None = None,
) -> None:
    """One full batch of each part and of every suite (compiles every program and
    reaches the working set of a batch and its checks), then the RSS baseline."""
    # A full world batch of every suite: the baseline must hold the working set of
    # checking one (a warm-up of one adversarial batch left the first two batches of
    # the run 5.7 % above it, and the RSS flat from then on).
    warm = dataclasses.replace(
        sizes,
        world_episodes=sizes.world_batch * len(SUITES),
        cid_decisions=sizes.cid_batch,
        capacity_decisions=sizes.cid_batch,
    )
    quiet = Monitor()
    world_soak(seed + 1, warm, quiet, _mute, SUITES, num_steps)
    cid_soak(seed + 1, warm.cid_decisions, sizes.cid_batch, quiet, None, _mute, overrides)
    cid_soak(
        seed + 1,
        warm.capacity_decisions,
        sizes.cid_batch,
        quiet,
        sizes.capacity_nodes,
        _mute,
        overrides,
    )
    monitor.failures += quiet.failures
    # The warm-up's high-water mark: the heap keeps what a batch freed (glibc does not
    # hand it back at once), so an RSS read between batches can be below the steady state.
    monitor.baseline_mb = max([*quiet.samples, rss_mb()])


def _mute(_: str) -> None:
    pass


def soak(
    seed: int,
    sizes: Sizes,
    log: Callable[[str], None] = _print,
    overrides: tuple[tuple[str, Any], ...] = (),
    num_steps: int | None = None,
) -> tuple[dict[str, Any], Monitor]:
    """Run every part after a warm-up; returns the figures and the monitor.

    `overrides` change the CID planner's settings (the test's small search),
    `num_steps` cuts the world episodes short (default: up to the time limit)."""
    monitor = Monitor()
    t0 = time.perf_counter()
    warm_up(seed, sizes, monitor, overrides, num_steps)
    warm_s = time.perf_counter() - t0
    log(f"warm-up {warm_s:.0f} s, RSS baseline {monitor.baseline_mb:.0f} MB")
    figures: dict[str, Any] = {"seed": seed, "sizes": dataclasses.asdict(sizes)}
    figures["warm_up_s"] = round(warm_s, 1)
    figures["world"] = world_soak(seed, sizes, monitor, log, SUITES, num_steps)
    figures["cid"] = cid_soak(
        seed, sizes.cid_decisions, sizes.cid_batch, monitor, None, log, overrides
    )
    figures["capacity"] = cid_soak(
        seed,
        sizes.capacity_decisions,
        sizes.cid_batch,
        monitor,
        sizes.capacity_nodes,
        log,
        overrides,
    )
    monitor.check(
        figures["capacity"]["capacity_exhausted"] > 0,
        f"no search of {sizes.capacity_nodes} nodes ran out of nodes",
    )
    figures["rss_mb"] = {
        "baseline": round(monitor.baseline_mb or 0.0, 1),
        "max_after_warm_up": round(max(monitor.samples), 1),
        "last": round(monitor.samples[-1], 1),
        "samples": len(monitor.samples),
        "samples_mb": [round(x, 1) for x in monitor.samples],
        "growth": round(monitor.growth(), 4),
    }
    figures["wall_s"] = round(time.perf_counter() - t0, 1)
    figures["failures"] = list(monitor.failures)
    return figures, monitor


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="the small sizes (QUICK)")
    defaults = Sizes()
    for field in dataclasses.fields(Sizes):
        flag = "--" + field.name.replace("_", "-")
        parser.add_argument(
            flag, type=int, default=None, help=f"default {getattr(defaults, field.name)}"
        )
    parser.add_argument(
        "--max-rss-growth", type=float, default=0.05, help="allowed RSS growth after warm-up"
    )
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    sizes = QUICK if args.quick else defaults
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(Sizes)}
    sizes = dataclasses.replace(sizes, **{k: v for k, v in given.items() if v is not None})
    if any(v < 1 for v in dataclasses.asdict(sizes).values()):
        parser.error("sizes must be >= 1")
    from cidjax import compile_cache

    compile_cache.enable()  # as every cidjax command: a rerun loads its programs
    _print(f"soak: seed {args.seed}, {sizes}, device {jax.devices()[0]}")
    figures, monitor = soak(args.seed, sizes)
    growth = figures["rss_mb"]["growth"]
    if growth > args.max_rss_growth:
        monitor.failures.append(f"RSS grew {100 * growth:.1f} % > {100 * args.max_rss_growth} %")
        figures["failures"] = list(monitor.failures)
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    print("SOAK FAILED" if monitor.failures else "SOAK OK")
    return 1 if monitor.failures else 0


if __name__ == "__main__":
    sys.exit(main())
