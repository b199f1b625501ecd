"""Your own POMDP on cidjax's IS-DESPOT: an unsignalised crossing with a hidden intent.

The ego approaches a crossing that another car also approaches. The other driver either
YIELDS (it stops at its stop line until the ego has cleared the crossing) or GOES (it
drives through, ignoring the ego); the ego sees where the other car is, not which driver
it is. Both cars move in cells, one step at a time:

- ego: cells 0 .. `GOAL`; actions WAIT (+0), CREEP (+1), GO (+2 cells);
- other: starts at cell 1-3 (seen), moves +1 cell with probability `P_MOVE` (else stays,
  so a driver who GOES may also pause at the stop line); a YIELDing one holds at
  `STOP_CELL` while the ego is before `CLEAR_CELL`;
- both paths cross at cells `CONFLICT` of each; both cars there after a step = crash;
- reward -1 per step, +10 on reaching the goal, -100 for a crash (both end the episode).

The model is a handful of pure functions for ONE scenario (`Model`, docs/despot.md); the
solver vmaps them over scenarios and actions. The script runs DESPOT in closed loop with
the particle filter (`run_episodes`) and two fixed policies on episodes of the same
distribution (DESPOT's own default policy alone among them), and prints their mean
discounted returns:

    python examples/custom_pomdp.py --episodes 100 --seed 0

DESPOT should beat all three: GO-always crashes into drivers who go, waiting until the
crossing is clear waits forever behind a driver who yields, and the cautious rollout
policy alone waits at every approach (it crashed in 1 of 1000 episodes, GO-always in
245). Measured (`--episodes 100 --seed 0`, one CPU core, 32 s in all): DESPOT 1.73 +-
0.19, cautious -1.53 +- 0.19, GO-always -13.79 +- 3.73, wait-until-clear -9.16 +- 0.64.
"""

from __future__ import annotations

import argparse
import functools

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot import Model, ParticleBelief, SearchParams, StepOutput
from cidjax.despot.base import model_random
from cidjax.despot.episodes import run_episodes
from cidjax.despot.problems.problem import Problem

WAIT, CREEP, GO = 0, 1, 2
YIELD, GOES = 0, 1
GOAL = 10
CONFLICT = (5, 6)  # cells of either path inside the crossing
STOP_CELL = 4  # the other's stop line, just before the crossing
CLEAR_CELL = 7  # the ego has cleared the crossing from here on
OTHER_END = 10
P_MOVE = 0.8
DISCOUNT = 0.95
MAX_STEPS = 30

# State: int32[4] = (ego cell, other cell, other's intent (hidden), other's previous cell).
# Params (every model function's first argument, traced: a sweep over them does not
# recompile): {"p_move": f32[]} the other's chance to move on per tick.
PARAMS = {"p_move": P_MOVE}


def _in_crossing(cell: jax.Array) -> jax.Array:
    return (cell >= CONFLICT[0]) & (cell <= CONFLICT[1])


def step(params: dict, state: jax.Array, action: jax.Array, random: jax.Array) -> StepOutput:
    """One 'tick': the ego moves by the action, the other by its intent and `random[0]`."""
    ego, other, intent = state[0], state[1], state[2]
    new_ego = jnp.minimum(ego + jnp.clip(action, 0, 2), GOAL)
    holds = (intent == YIELD) & (other == STOP_CELL) & (ego < CLEAR_CELL)
    moves = (random[0] < params["p_move"]) & ~holds
    new_other = jnp.where(moves, jnp.minimum(other + 1, OTHER_END), other)
    crash = _in_crossing(new_ego) & _in_crossing(new_other)
    arrived = (new_ego >= GOAL) & ~crash
    reward = -1.0 + jnp.where(arrived, 10.0, 0.0) + jnp.where(crash, -100.0, 0.0)
    next_state = jnp.stack([new_ego, new_other, intent, other]).astype(jnp.int32)
    return StepOutput(next_state, reward.astype(jnp.float32), new_other, crash | arrived)


def upper_bound(params: dict, state: jax.Array) -> jax.Array:
    """Straight to the goal at 2 cells per step with no crash: no policy does better."""
    del params
    n = (GOAL - state[0] + 1) // 2  # steps left at full speed
    g = jnp.float32(DISCOUNT) ** n.astype(jnp.float32)
    value = -(1.0 - g) / (1.0 - DISCOUNT) + 10.0 * g / DISCOUNT
    return jnp.where(n > 0, value, 0.0).astype(jnp.float32)


def cautious_policy(
    params: dict, state: jax.Array, last_obs: jax.Array, random: jax.Array
) -> jax.Array:
    """The lower bound's policy, on what the ego sees only (its cell, the other's cell now
    and one step ago): GO once the other is past the crossing, the ego is already in it,
    or the other has waited at its stop line for a step; otherwise WAIT."""
    del params, last_obs, random
    ego, other, prev = state[0], state[1], state[3]
    waited = (other == STOP_CELL) & (prev == STOP_CELL)
    go = (other > CONFLICT[1]) | (ego >= CONFLICT[0]) | waited
    return jnp.where(go, GO, WAIT).astype(jnp.int32)


MODEL = Model(
    num_actions=3,
    discount=DISCOUNT,
    step=step,
    upper_bound=upper_bound,
    default_policy=cautious_policy,
    num_random=1,
    name="crossing",
)


def sample_state(key: jax.Array) -> jax.Array:
    """A true start: the other at cell 1-3, either intent with probability 1/2."""
    k1, k2 = jax.random.split(key)
    other = jax.random.randint(k1, (), 1, 4)
    intent = jax.random.randint(k2, (), 0, 2)
    return jnp.stack([jnp.int32(0), other, intent, other]).astype(jnp.int32)


def initial_belief(true_state: jax.Array, num_particles: int = 200) -> ParticleBelief:
    """The ego knows both cells, not the intent: half the particles per intent."""
    intent = jnp.arange(num_particles, dtype=jnp.int32) % 2
    states = jnp.broadcast_to(true_state, (num_particles, 4)).at[:, 2].set(intent)
    weights = jnp.full((num_particles,), 1.0 / num_particles, jnp.float32)
    return ParticleBelief(states.astype(jnp.int32), weights)


PROBLEM = Problem(
    name="crossing",
    model=MODEL,
    initial_belief=initial_belief,
    sample_state=sample_state,
    max_steps=MAX_STEPS,
    resample_threshold=0.5,
    params=PARAMS,
)


def go_always(state: jax.Array) -> jax.Array:
    return jnp.int32(GO)


def cautious(state: jax.Array) -> jax.Array:
    """The lower bound's policy on its own (no search)."""
    return cautious_policy(PARAMS, state, jnp.int32(0), jnp.zeros((1,), jnp.float32))


def wait_until_clear(state: jax.Array) -> jax.Array:
    """GO once the other is past the crossing (or the ego is in it), else WAIT."""
    return jnp.where((state[1] > CONFLICT[1]) | (state[0] >= CONFLICT[0]), GO, WAIT)


@functools.partial(jax.jit, static_argnums=(0, 2))
def fixed_policy_returns(policy, seed: jax.Array, num_episodes: int) -> jax.Array:
    """Discounted returns f32[num_episodes] of a policy of the observable state."""

    def episode(key):
        k_state, k_run = jax.random.split(key)

        def tick(carry, k):
            state, done, ret, disc = carry
            out = step(PARAMS, state, policy(state), model_random(MODEL, k))
            ret = ret + jnp.where(done, 0.0, disc * out.reward)
            return (out.state, done | out.terminal, ret, disc * DISCOUNT), None

        init = (sample_state(k_state), jnp.bool_(False), jnp.float32(0.0), jnp.float32(1.0))
        (_, _, ret, _), _ = jax.lax.scan(tick, init, jax.random.split(k_run, MAX_STEPS))
        return ret

    keys = jax.random.split(jax.random.PRNGKey(seed), num_episodes)
    return jax.vmap(episode)(keys)


def compare(episodes: int, seed: int, scenarios: int, trials: int) -> dict[str, tuple]:
    """Mean discounted return and its standard error per policy."""
    params = SearchParams(
        num_scenarios=scenarios, max_depth=MAX_STEPS, num_nodes=4096, num_trials=trials
    )
    despot = run_episodes(PROBLEM, params, seed, episodes, batch=min(episodes, 10))
    rows = {"despot": (despot.mean, despot.stderr)}
    fixed = (
        ("cautious", cautious),
        ("go-always", go_always),
        ("wait-until-clear", wait_until_clear),
    )
    for name, policy in fixed:
        r = np.asarray(fixed_policy_returns(policy, seed, episodes), np.float64)
        rows[name] = (float(r.mean()), float(r.std(ddof=1) / np.sqrt(len(r))))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", type=int, default=200, help="K")
    parser.add_argument("--trials", type=int, default=50, help="trials per move")
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error(f"--episodes must be >= 2, got {args.episodes}")
    rows = compare(args.episodes, args.seed, args.scenarios, args.trials)
    print(f"{'policy':<18} mean discounted return over {args.episodes} episodes")
    for name, (mean, se) in rows.items():
        print(f"{name:<18} {mean:7.2f} +- {se:.2f}")


if __name__ == "__main__":
    main()
