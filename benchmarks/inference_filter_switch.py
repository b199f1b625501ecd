"""Scenario 5 (a laterally erratic driver turns normal): does the style belief follow?

Rolls out `scenario-5` episodes of the world (the ego waits, so that no crash ends an
episode before the switches), runs the online
inference step every 0.25 s with the shipped classifiers, and compares the style
belief (argmax) with the ground truth for: the filter with the shipped forgetting
factor, pure eq. 1 (forgetting 1), and the single 1 s window (no filter). Prints the
accuracy overall, in the 10 s after each switch, and the median delay until the belief
first names the new style (a switch never recognised before the episode ends counts as
the rest of the episode).

Usage: .venv/bin/python benchmarks/inference_filter_switch.py [--episodes 16] [--steps 240]
(the second driver switches at 30-50 s; use --steps 240 or more)
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.inference import (
    POSE_HISTORY,
    init_filter_state,
    load_default_classifiers,
    online_step,
)
from cidjax.inference.features import window_features
from cidjax.interface import EgoCommand, SpeedMode
from cidjax.types import STEP_SECONDS, Action
from cidjax.world import rollout_batch
from cidjax.world.config import default_world_config
from cidjax.world.scenarios import episode_keys, sample_suite


def hold_back_policy(key, obs):
    """The ego waits (target speed 0) so that the episode is not cut short by a crash."""
    del key, obs
    return EgoCommand(
        action=jnp.int32(Action.LANE_KEEP),
        speed_mode=jnp.int32(SpeedMode.TARGET_SPEED),
        speed_value=jnp.float32(0.0),
    )


def run_filter(clf, rec, forgetting):
    """Style argmax `[E, T, V]` of the online step over whole records (host loop over t)."""
    clf = clf.replace(style=clf.style.replace(forgetting=jnp.float32(forgetting)))
    e, t, v = rec.x.shape
    step = jax.jit(jax.vmap(online_step, in_axes=(None, 0, 0, 0, 0, 0)))
    state = jax.vmap(lambda _: init_filter_state(clf, v))(jnp.arange(e))
    single_fn = jax.jit(
        jax.vmap(lambda r, hx, hy, hv: clf.style.probs(window_features(r, hx, hy, hv)[1]))
    )
    out = np.full((e, t, v), -1, np.int32)
    single = np.full((e, t, v), -1, np.int32)
    valid = rec.valid & rec.alive[:, :, None]
    for k in range(POSE_HISTORY - 1, t):
        sl = slice(k - POSE_HISTORY + 1, k + 1)
        hx, hy, hv = rec.x[:, sl], rec.y[:, sl], valid[:, sl]
        state, _, probs = step(clf, state, hx, hy, hv, rec.road)
        full = np.asarray(hv.all(1))
        out[:, k] = np.where(full, np.asarray(probs.argmax(-1)), -1)
        sp = np.asarray(single_fn(rec.road, hx, hy, hv).argmax(-1))
        single[:, k] = np.where(full, sp, -1)
    return out, single


def summarise(pred, rec, name):
    style = np.asarray(rec.style)
    mask = pred >= 0
    mask[:, :, 0] = False
    acc = float(np.mean(pred[mask] == style[mask]))
    switch = np.zeros_like(mask)
    switch[:, 1:] = style[:, 1:] != style[:, :-1]
    delays, after = [], []
    for ei, ti, vi in zip(*np.nonzero(switch), strict=True):
        horizon = min(style.shape[1], ti + int(10 / STEP_SECONDS))
        seg = pred[ei, ti:horizon, vi]
        ok = seg[seg >= 0] == style[ei, ti, vi]
        after.extend(ok.tolist())
        hit = np.nonzero(pred[ei, ti:, vi] == style[ei, ti, vi])[0]
        delays.append((hit[0] if hit.size else style.shape[1] - ti) * STEP_SECONDS)
    print(
        f"{name:<22} accuracy {acc:.3f}   10 s after a switch {np.mean(after):.3f}   "
        f"median delay {np.median(delays):.2f} s   (switches: {len(delays)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--steps", type=int, default=240)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.episodes))
    config = default_world_config()
    scenarios = sample_suite("scenario-5", seeds, config)
    rec = rollout_batch(
        episode_keys(seeds), scenarios, config, hold_back_policy, num_steps=args.steps
    )
    alive_s = np.asarray(rec.alive).sum(1) * STEP_SECONDS
    clf = load_default_classifiers()
    lam = float(clf.style.forgetting)
    shipped, single = run_filter(clf, rec, lam)
    pure, _ = run_filter(clf, rec, 1.0)
    print(
        f"scenario-5, {args.episodes} episodes x {args.steps * STEP_SECONDS:.0f} s "
        f"(ego waits; episodes ran {alive_s.min():.0f}-{alive_s.max():.0f} s)"
    )
    summarise(shipped, rec, f"filter (lambda={lam:g})")
    summarise(pure, rec, "pure eq. 1 (lambda=1)")
    summarise(single, rec, "single 1 s window")


if __name__ == "__main__":
    main()
