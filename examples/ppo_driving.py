"""Train Brax's PPO on `DrivingEnv` and compare the learned policy with lane keeping.

A starting point for reinforcement learning in the cidjax world: Brax's PPO as it is,
on the traffic world behind Brax's `Env` (`cidjax.world.brax_env`). It prints PPO's
evaluation return as training goes, then the collision rate, success rate and mean
return of the trained policy and of lane keeping (the world's default ego) on the same
evaluation episodes, writes them to `--json` and animates the trained policy on the
first evaluation scenario as `--gif`.

    pip install -e ".[rl]"
    python examples/ppo_driving.py --scenario adversarial --timesteps 200000 --seed 0

`--timesteps 20000 --envs 16` took 4-5 min on a shared 2-core CPU, most of it compiling
(docs/world.md); a useful policy takes millions of steps (an accelerator: raise `--envs`
to thousands).
"""

from __future__ import annotations

import argparse
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo
from jax.sharding import Mesh, NamedSharding, PartitionSpec

import cidjax.world as world
from cidjax.io import atomic_write_json
from cidjax.world.brax_env import DrivingEnv
from cidjax.world.export import episode_summary
from cidjax.world.render import render_gif
from cidjax.world.types import Outcome


def _device_put_replicated(tree, devices):
    """JAX's documented replacement for `jax.device_put_replicated` (removed in JAX 0.10),
    which Brax 0.14's PPO still calls (google/brax#671)."""
    sharding = NamedSharding(Mesh(np.array(devices), ("x",)), PartitionSpec("x"))
    return jax.tree.map(lambda y: jax.device_put(jnp.stack([y] * len(devices)), sharding), tree)


if not hasattr(jax, "device_put_replicated"):
    jax.device_put_replicated = _device_put_replicated


def evaluate(env: DrivingEnv, policy, keys: jax.Array, steps: int) -> dict[str, float]:
    """Collision rate, success rate and mean undiscounted return of `policy(obs, key)` on
    one episode per key (batched, `steps` steps at most)."""

    def run(key):
        def body(carry, _):
            state, key, total = carry
            key, k_act = jax.random.split(key)
            state = env.step(state, policy(state.obs, k_act))
            return (state, key, total + state.reward), None

        state = env.reset(key)
        (state, _, total), _ = jax.lax.scan(body, (state, key, jnp.float32(0.0)), None, steps)
        return total, state.pipeline_state.outcome

    totals, outcomes = jax.jit(jax.vmap(run))(keys)
    outcomes = np.asarray(outcomes)
    return {
        "episodes": int(len(outcomes)),
        "collision_rate": float(np.mean(outcomes == Outcome.COLLISION)),
        "success_rate": float(np.mean(outcomes == Outcome.SUCCESS)),
        "mean_return": float(np.mean(np.asarray(totals))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="adversarial")
    parser.add_argument("--bank", type=int, default=64, help="scenarios reset draws from")
    parser.add_argument("--timesteps", type=int, default=200_000)
    parser.add_argument("--envs", type=int, default=64, help="parallel training episodes")
    parser.add_argument("--episode-length", type=int, default=400, help="steps of 0.25 s")
    parser.add_argument("--eval-episodes", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="write the figures to this file")
    parser.add_argument("--gif", help="animate the trained policy on one evaluation episode")
    args = parser.parse_args()

    env = DrivingEnv(args.scenario, num_scenarios=args.bank, seed=args.seed)
    # Evaluation episodes come from another bank, so the comparison is on unseen ones.
    eval_env = DrivingEnv(args.scenario, num_scenarios=args.bank, seed=args.seed + 1)
    start = time.time()

    def progress(step, metrics):
        print(
            f"{time.time() - start:7.1f} s  step {step:>9}  eval return "
            f"{float(metrics['eval/episode_reward']):8.2f}",
            flush=True,
        )

    make_inference, params, _ = ppo.train(
        environment=env,
        num_timesteps=args.timesteps,
        episode_length=args.episode_length,
        num_envs=args.envs,
        batch_size=args.envs,
        num_minibatches=4,
        unroll_length=20,
        num_updates_per_batch=4,
        learning_rate=3e-4,
        entropy_cost=1e-3,
        discounting=0.99,
        normalize_observations=True,
        num_evals=5,
        num_eval_envs=args.envs,
        seed=args.seed,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=(64, 64)
        ),
        progress_fn=progress,
    )
    train_s = time.time() - start
    inference = make_inference(params, deterministic=True)
    keys = jax.random.split(jax.random.PRNGKey(10_000 + args.seed), args.eval_episodes)
    results = {
        "scenario": args.scenario,
        "timesteps": args.timesteps,
        "seed": args.seed,
        "train_s": round(train_s, 1),
        "ppo": evaluate(
            eval_env, lambda obs, key: inference(obs, key)[0], keys, args.episode_length
        ),  # fmt: skip
        "lane_keep": evaluate(
            eval_env, lambda obs, key: jnp.zeros(env.action_size), keys, args.episode_length
        ),
    }
    for name in ("ppo", "lane_keep"):
        r = results[name]
        print(
            f"{name:9s}: collision rate {r['collision_rate']:.3f}, success rate "
            f"{r['success_rate']:.3f}, mean return {r['mean_return']:.1f} "
            f"({r['episodes']} episodes)"
        )
    print(f"training took {train_s:.0f} s")
    if args.json:
        atomic_write_json(args.json, results)
    if args.gif:
        policy = eval_env.world_policy(lambda obs, key: inference(obs, key)[0])
        scenario = jax.tree.map(lambda leaf: leaf[0], eval_env.bank)
        record = world.rollout(keys[0], scenario, eval_env.config, policy)
        frames = render_gif(record, args.gif, progress=False)
        print(episode_summary(record, "trained policy"), f"({frames} frames in {args.gif})")


if __name__ == "__main__":
    main()
