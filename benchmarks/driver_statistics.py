"""How human are the world's drivers? The statistics of docs/world.md's driver table.

Simulates, for the shipped default world and a second world config (default:
configs/world/human.yaml), side by side, with a lane-keeping ego:

- the `normal` suite (6-11 normal drivers on the paper's roads, 13 m/s);
- free flow: 3 lanes, speed limit 25 m/s, 7 normal drivers spread over 600 m;
- congested: 2 lanes, speed limit 12 m/s, the left lane ends at 300 m, 11 normal drivers
  packed 10-14 m apart at 0-6 m/s (a merge bottleneck: stop and go);
- styles: one vehicle of each `Style` far apart on a 3-lane road (as tests/world/test_styles.py).

and prints, for the normal drivers of the first three and per style for the last: the
lateral offset from the lane centre while keeping the lane (median, 90th percentile),
the lateral speed while keeping the lane (median, 90th percentile of |dy/dt| over 0.25 s),
the acceleration spread (median over vehicles of the std of their acceleration), the
within-window variance of the 0.25 s longitudinal step (windows of 4 steps, median), the
lane-change durations (runs of a lane-change intent, s), the speed range (percentiles
and the share of 1 s windows slower than 4 or faster than 14 m/s) and the rate of
normal-normal collisions (episodes with an exo-exo overlap). Usage:

    python benchmarks/driver_statistics.py --seed 0 --world-config configs/world/human.yaml
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import numpy as np

import cidjax.world as world
from cidjax import road as rd
from cidjax.compile_cache import enable as enable_compile_cache
from cidjax.types import Intent, Style
from cidjax.world import scenarios as sc
from cidjax.world.config import CONFIG_DIR, default_world_config, load_world_config

STEP_S = 0.25


def _stack(params):
    return jax.tree.map(lambda *a: np.stack(a), *params)


def _free_flow(rng, config, episodes):
    road = rd.make_road(3, length=1500.0, speed_limit=25.0, goal_x=1450.0, dest_lane=1)
    out = []
    for _ in range(episodes):
        vehicles = [{"x": 10.0, "lane": 1, "speed": 22.0}]
        xs = np.sort(rng.uniform(40.0, 640.0, 7))
        for x in xs:
            lane = int(rng.integers(3))
            if any(v["lane"] == lane and abs(v["x"] - x) < 20.0 for v in vehicles):
                continue
            vehicles.append({"x": float(x), "lane": lane, "speed": float(rng.uniform(16, 24))})
        out.append(sc.build_scenario_params(road, vehicles, config, name="free-flow"))
    return _stack(out)


def _congested(rng, config, episodes):
    road = rd.make_road(
        2,
        length=700.0,
        speed_limit=12.0,
        lane_start_x=[0.0, 0.0],
        lane_end_x=[700.0, 300.0],
        goal_x=650.0,
        dest_lane=0,
    )
    out = []
    for _ in range(episodes):
        vehicles = [{"x": 10.0, "lane": 0, "speed": 3.0}]
        for lane in (0, 1):
            x = 30.0 + rng.uniform(0, 6)
            while len(vehicles) < 12 and x < 260.0:
                vehicles.append({"x": float(x), "lane": lane, "speed": float(rng.uniform(0, 6))})
                x += 4.5 + rng.uniform(10.0, 14.0)
        out.append(sc.build_scenario_params(road, vehicles[:12], config, name="congested"))
    return _stack(out)


def _styles(rng, config, episodes):
    road = rd.make_road(3, length=1500.0, goal_x=1450.0, dest_lane=1)
    out = []
    for _ in range(episodes):
        vehicles = [{"x": 5.0, "lane": 1, "speed": 0.0}]
        for k, style in enumerate(Style):
            vehicles.append(
                {
                    "x": 120.0 + 90.0 * k + rng.uniform(-10, 10),
                    "lane": 1,
                    "speed": 8.0,
                    "desired_speed": 8.0,
                    "style": style.name,
                }
            )
        out.append(sc.build_scenario_params(road, vehicles, config, name="styles"))
    return _stack(out)


def _lane_runs(intent, valid):
    """Durations (s) of complete runs of a lane-change intent. intent, valid: [T, V]."""
    durations = []
    changing = (intent != Intent.LANE_KEEP) & valid
    for v in range(intent.shape[1]):
        run = 0
        for t in range(intent.shape[0]):
            if changing[t, v]:
                run += 1
                continue
            if run and t - run > 0 and valid[t, v]:  # started after row 0, ended in view
                durations.append(run * STEP_S)
            run = 0
    return durations


def statistics(rec, select) -> dict[str, float]:
    """The driver table's statistics over the exo-vehicles `select(style) -> bool[B, V]`."""
    x, y = np.asarray(rec.x), np.asarray(rec.y)
    speed, accel = np.asarray(rec.speed), np.asarray(rec.accel)
    valid = np.asarray(rec.valid) & np.asarray(rec.alive)[:, :, None]
    intent, style = np.asarray(rec.intent), np.asarray(rec.style)
    width = np.asarray(rec.road.lane_width)[:, None, None]
    chosen = select(style[:, 0]) & (np.arange(x.shape[-1]) > 0)[None, :]  # [B, V]
    keep = valid & (intent == Intent.LANE_KEEP) & chosen[:, None, :]
    lane = np.floor(y / width)
    offset = np.abs(y - (lane + 0.5) * width)
    # 0.25 s differences over rows kept on both ends.
    both = keep[:, 1:] & keep[:, :-1]
    lat_speed = np.abs(np.diff(y, axis=1)) / STEP_S
    # Windows of 5 poses (4 steps) where the vehicle is valid throughout.
    b, t, v = x.shape
    w = (t - 1) // 4
    steps = np.diff(x, axis=1)[:, : w * 4].reshape(b, w, 4, v)
    ok = (valid[:, 1:] & valid[:, :-1])[:, : w * 4].reshape(b, w, 4, v).all(axis=2)
    ok &= chosen[:, None, :]
    step_var = steps.var(axis=2)[ok]
    window_speed = steps.mean(axis=2)[ok] / STEP_S
    accel_std = [
        accel[i, valid[i, :, j], j].std()
        for i in range(b)
        for j in range(v)
        if chosen[i, j] and valid[i, :, j].sum() > 8
    ]
    durations = []
    for i in range(b):
        durations += _lane_runs(intent[i][:, chosen[i]], valid[i][:, chosen[i]])
    speeds = speed[valid & chosen[:, None, :]]
    result = {
        "offset_median": np.median(offset[keep]),
        "offset_p90": np.percentile(offset[keep], 90),
        "lat_speed_median": np.median(lat_speed[both]),
        "lat_speed_p90": np.percentile(lat_speed[both], 90),
        "accel_std": np.median(accel_std),
        "step_var_median": np.median(step_var),
        "lc_count": len(durations),
        "lc_mean": np.mean(durations) if durations else np.nan,
        "lc_p10": np.percentile(durations, 10) if durations else np.nan,
        "lc_p90": np.percentile(durations, 90) if durations else np.nan,
        "lc_min": np.min(durations) if durations else np.nan,
        "lc_max": np.max(durations) if durations else np.nan,
        "speed_min": speeds.min(),
        "speed_p5": np.percentile(speeds, 5),
        "speed_p95": np.percentile(speeds, 95),
        "speed_max": speeds.max(),
        "outside_4_14": np.mean((window_speed < 4.0) | (window_speed > 14.0)),
        "exo_collision_rate": np.asarray(rec.exo_collision).any(axis=1).mean(),
        "nan": float(any(np.isnan(np.asarray(leaf)).any() for leaf in (x, y, speed, accel))),
    }
    top = np.asarray(rec.road.num_lanes)[:, None, None] * width
    half = 0.5 * np.asarray(rec.width)[:, None, :]
    result["off_road_rows"] = int((valid & ((y < -half) | (y > top + half))).sum())
    return {k: float(val) for k, val in result.items()}


ROWS = (
    ("offset_median", "lateral offset from the centre, median (m)", 2),
    ("offset_p90", "lateral offset, 90th percentile (m)", 2),
    ("lat_speed_median", "lateral speed keeping the lane, median (m/s)", 3),
    ("lat_speed_p90", "lateral speed keeping the lane, 90th pct (m/s)", 3),
    ("accel_std", "acceleration std per vehicle, median (m/s^2)", 3),
    ("step_var_median", "within-window variance of the 0.25 s step, median (m^2)", 5),
    ("lc_count", "lane changes", 0),
    ("lc_mean", "lane-change duration, mean (s)", 2),
    ("lc_p10", "lane-change duration, 10th pct (s)", 2),
    ("lc_p90", "lane-change duration, 90th pct (s)", 2),
    ("lc_min", "lane-change duration, min (s)", 2),
    ("lc_max", "lane-change duration, max (s)", 2),
    ("speed_min", "speed, min (m/s)", 1),
    ("speed_p5", "speed, 5th pct (m/s)", 1),
    ("speed_p95", "speed, 95th pct (m/s)", 1),
    ("speed_max", "speed, max (m/s)", 1),
    ("outside_4_14", "share of 1 s windows < 4 or > 14 m/s", 2),
    ("exo_collision_rate", "episodes with a normal-normal collision", 3),
    ("off_road_rows", "vehicle rows off the road", 0),
    ("nan", "NaN found (1 = yes)", 0),
)


def _fmt(value: float, digits: int) -> str:
    return "-" if np.isnan(value) else f"{value:.{digits}f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--world-config",
        type=Path,
        default=CONFIG_DIR / "human.yaml",
        help="the world compared with the shipped default (default: configs/world/human.yaml)",
    )
    parser.add_argument("--episodes", type=int, default=32, help="episodes per regime")
    parser.add_argument("--duration", type=float, default=60.0, help="s per episode")
    args = parser.parse_args()
    enable_compile_cache()
    configs = {
        "default": default_world_config(),
        args.world_config.stem: load_world_config(args.world_config),
    }
    steps = int(round(args.duration / STEP_S))
    seeds = [args.seed * 100_000 + i for i in range(args.episodes)]
    keys = sc.episode_keys(seeds)
    normal = lambda s: s == Style.NORMAL  # noqa: E731
    tables: dict[str, dict[str, dict[str, float]]] = {}
    style_tables: dict[str, dict[str, dict[str, float]]] = {}
    for name, config in configs.items():
        start = time.perf_counter()
        rng = np.random.default_rng(args.seed)
        suites = {
            "normal suite": sc.sample_suite("normal", seeds, config),
            "free flow": _free_flow(rng, config, args.episodes),
            "congested": _congested(rng, config, args.episodes),
        }
        records = {
            label: world.rollout_batch(keys, suite, config, num_steps=steps)
            for label, suite in suites.items()
        }
        merged = jax.tree.map(lambda *a: np.concatenate(a), *records.values())
        tables[name] = {label: statistics(rec, normal) for label, rec in records.items()}
        tables[name]["all three"] = statistics(merged, normal)
        styles = world.rollout_batch(
            keys, _styles(rng, config, args.episodes), config, num_steps=steps
        )
        style_tables[name] = {s.name: statistics(styles, lambda st, s=s: st == s) for s in Style}
        print(f"[{name}: {time.perf_counter() - start:.0f} s]")

    names = list(configs)
    print(
        f"\nNormal drivers, {args.episodes} episodes x {args.duration:.0f} s per regime, "
        f"seed {args.seed}; columns: world / regime\n"
    )
    columns = [(n, r) for n in names for r in tables[n]]
    print("| statistic | " + " | ".join(f"{n} / {r}" for n, r in columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for key, label, digits in ROWS:
        cells = [_fmt(tables[n][r][key], digits) for n, r in columns]
        print(f"| {label} | " + " | ".join(cells) + " |")
    print(f"\nStyles (one vehicle each, desired speed 8 m/s), {args.episodes} episodes\n")
    columns = [(n, s.name) for n in names for s in Style]
    print("| statistic | " + " | ".join(f"{n} / {s}" for n, s in columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for key, label, digits in ROWS:
        if key in ("exo_collision_rate", "outside_4_14"):
            continue
        cells = [_fmt(style_tables[n][s][key], digits) for n, s in columns]
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
