"""How well does CID's model read where a signalling car is going? (`model.initial_state`)

A car that reports a lane change (the world's intent label, held 0.5 s past its end as
the classifier's lag does) is either *going*: it will be in the next lane in its
intent's direction within `--horizon` s, or *arriving*: it has crossed into its lane
already (or gives up). The model must tell them apart from what it observes: the car's
offset from its lane centre and its lateral motion over the 4-pose history (0.75 s).
This script rolls out the world with a lane-keeping ego and scores, for each rule, the
share of going rows the model sees as going and of arriving rows it sees as arriving:

- `offset`: arriving while less than ARRIVAL_MARGIN past the centre (cidjax <= 0.3.x);
- `offset+motion`: as `offset`, but near the centre (not ARRIVAL_APPROACH short of it) a
  car arrives only if it moved at least ARRIVAL_MIN_MOVE in its intent's direction and
  its lateral motion is slowing; one that holds still waits to change, one speeding up
  sideways starts to: the model's rule since 2026-12-24.

    python benchmarks/exo_target_lanes.py --suite normal-dense --episodes 16 --seed 0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import cidjax.world as world
from cidjax.cid.model import ARRIVAL_MARGIN, arrives_in_lane
from cidjax.compile_cache import enable as enable_compile_cache
from cidjax.types import HISTORY_STEPS, STEP_SECONDS, Intent
from cidjax.world import scenarios as sc
from cidjax.world.config import default_world_config, load_world_config

LAG_STEPS = 2
"""Steps a label is held past its end (the classifier reports a change that long)."""


def signalling_rows(rec, horizon_steps: int) -> dict[str, np.ndarray]:
    """Per exo car-step with a (lagged) lane-change label: `going` (bool), `past_centre`
    (m past the lane centre in the label's direction) and `arriving` (the model's rule,
    `arrives_in_lane`, on the car's last HISTORY_STEPS poses)."""
    y = np.asarray(rec.y)
    valid = np.asarray(rec.valid) & np.asarray(rec.alive)[:, :, None]
    label = np.asarray(rec.intent)
    held = label.copy()
    for lag in range(1, LAG_STEPS + 1):
        before = np.roll(label, lag, axis=1)
        before[:, :lag] = Intent.LANE_KEEP
        held = np.where((held == Intent.LANE_KEEP) & (before != Intent.LANE_KEEP), before, held)
    direction = np.select(
        [held == Intent.LEFT_LANE_CHANGE, held == Intent.RIGHT_LANE_CHANGE], [1, -1], 0
    )
    width = np.asarray(rec.road.lane_width)[:, None, None]
    lane = np.floor(y / width)
    past_centre = direction * (y - (lane + 0.5) * width)
    back = HISTORY_STEPS - 1
    b, t, v = y.shape
    hist = np.stack([y[:, i : t - back + i] for i in range(HISTORY_STEPS)])  # [4, B, T-3, V]
    arriving = np.zeros_like(y, bool)
    arriving[:, back:] = np.asarray(
        arrives_in_lane(
            direction[:, back:].astype(np.float32), past_centre[:, back:], y[:, back:], hist
        )
    )
    going = np.zeros_like(y, bool)
    seen = np.zeros_like(y, bool)
    for k in range(back, t - horizon_steps):
        window = lane[:, k : k + horizon_steps + 1]
        going[:, k] = np.any(window == (lane[:, k] + direction[:, k])[:, None], axis=1)
        seen[:, k] = valid[:, k] & valid[:, k + horizon_steps]
    rows = seen & (direction != 0) & (np.arange(v) > 0)
    return {
        "going": going[rows],
        "past_centre": past_centre[rows],
        "arriving": arriving[rows],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="normal-dense")
    parser.add_argument("--world-config", type=Path, default=None)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--duration", type=float, default=80.0, help="s per episode")
    parser.add_argument("--horizon", type=float, default=8.0, help="s to see it change lanes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    enable_compile_cache()
    config = (
        default_world_config()
        if args.world_config is None
        else load_world_config(args.world_config)
    )
    seeds = [args.seed * 100_000 + i for i in range(args.episodes)]
    suite = sc.sample_suite(args.suite, seeds, config)
    rec = world.rollout_batch(
        sc.episode_keys(seeds), suite, config, num_steps=int(args.duration / STEP_SECONDS)
    )
    rows = signalling_rows(rec, int(round(args.horizon / STEP_SECONDS)))
    going, past, motion_rule = (rows[k] for k in ("going", "past_centre", "arriving"))
    offset_rule = past < ARRIVAL_MARGIN
    world_name = "default" if args.world_config is None else args.world_config.stem
    print(
        f"{args.suite} ({world_name} world), {args.episodes} episodes, seed {args.seed}: "
        f"{going.sum()} going and {(~going).sum()} arriving rows"
    )
    print("| rule | going seen as going | arriving seen as arriving |")
    print("|---|---:|---:|")
    for name, arriving in (("offset", offset_rule), ("offset+motion", motion_rule)):
        print(f"| {name} | {np.mean(~arriving[going]):.3f} | {np.mean(arriving[~going]):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
