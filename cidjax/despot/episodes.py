"""Closed-loop evaluation of the solver on a `Problem`: full episodes, batched B at a time.

Each move: K scenarios are sampled from the particle belief, DESPOT searches (a trial
budget, or a wall-clock budget per move), the chosen action is executed in the true
environment (the model's `step` with the episode's own key), and the particle filter
updates the belief. Returns the total discounted return per episode and timings.

Timing: with batch B = 1, `time_per_move_s` is the wall time of one search (DESPOT's
"time per move"); with B > 1 the searches of B episodes run together and the figure is the
amortised wall time per episode-move. Compile time is measured separately and excluded.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.despot import belief as belief_lib
from cidjax.despot.base import SearchParams, model_random
from cidjax.despot.lockstep import lockstep_params
from cidjax.despot.problems.problem import Problem
from cidjax.despot.search import search, search_for_time


@dataclasses.dataclass
class EpisodeResults:
    """Per-episode returns and aggregate search statistics of a run (host numpy)."""

    returns: np.ndarray  # f64[N] total discounted return per episode
    steps: np.ndarray  # int[N] moves per episode
    search_seconds: float  # wall time spent in searches (compile excluded)
    episode_moves: int  # number of (episode, move) searches that counted
    trials: int  # trials summed over counted searches
    scenario_steps: int  # scenario-steps summed over counted searches
    capacity_exhausted: int  # counted searches that ran out of node capacity
    compile_seconds: float
    batch: int

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def stderr(self) -> float:
        n = len(self.returns)
        return float(np.std(self.returns, ddof=1) / np.sqrt(n)) if n > 1 else float("nan")

    @property
    def time_per_move(self) -> float:
        return self.search_seconds / max(self.episode_moves, 1)

    @property
    def trials_per_move(self) -> float:
        return self.trials / max(self.episode_moves, 1)

    @property
    def scenario_steps_per_s(self) -> float:
        return self.scenario_steps / max(self.search_seconds, 1e-12)


@functools.lru_cache(maxsize=16)
def _episode_fns(problem: Problem, params: SearchParams, lockstep: bool = False):
    model = problem.model
    k = params.num_scenarios

    def start(key):
        state = problem.sample_state(key)
        return state, problem.initial_belief(state)

    def sample(key, belief):
        return belief_lib.sample_scenarios(key, belief, k)

    def plan(key, belief, model_params):
        k1, k2 = jax.random.split(key)
        states, weights = sample(k1, belief)
        return search(k2, model, params, model_params, states, weights)

    def env_step(key, state, bel, action, model_params):
        k1, k2 = jax.random.split(key)
        out = model.step(model_params, state, action, model_random(model, k1))
        new_bel, _ = belief_lib.update(
            k2,
            model,
            model_params,
            bel,
            action,
            out.obs,
            resample_threshold=problem.resample_threshold,
        )
        return out.state, new_bel, out.reward, out.terminal

    v = jax.vmap
    # The searches of a batch run one after the other (lax.map; the faster on XLA:CPU,
    # docs/despot.md) or in lockstep (vmap with params.batch_axis); the cheap parts are
    # vmapped. The problem's params are shared by the batch (an argument: not in the cache key).
    if lockstep:
        batched_plan = jax.vmap(plan, in_axes=(0, 0, None), axis_name=params.batch_axis)
    else:

        def batched_plan(keys, bel, model_params):
            return jax.lax.map(lambda x: plan(*x, model_params), (keys, bel))

    batched_env = v(env_step, in_axes=(0, 0, 0, 0, None))
    return jax.jit(v(start)), jax.jit(v(sample)), jax.jit(batched_plan), jax.jit(batched_env)


def run_episodes(
    problem: Problem,
    params: SearchParams,
    seed: int,
    num_episodes: int,
    batch: int = 1,
    time_per_move: float | None = None,
    progress: bool = True,
    chunk: int = 1,
    lockstep: bool = False,
) -> EpisodeResults:
    """Run `num_episodes` full episodes, `batch` at a time; same seed -> same episodes.

    time_per_move: None uses the trial budget `params.num_trials` per move; a number gives
    DESPOT's wall-clock budget per move (seconds, for the whole batch's searches together),
    spent in jitted chunks of `chunk` trials. lockstep: the batch's searches run side by
    side (`search_batch(vectorize=True)`) instead of one after another; same results.
    """
    if num_episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {num_episodes}")
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    if time_per_move is not None and time_per_move <= 0:
        raise ValueError(f"time_per_move must be > 0 seconds, got {time_per_move}")
    if lockstep:
        params = lockstep_params(params)
    start_fn, sample_fn, plan_fn, env_fn = _episode_fns(problem, params, lockstep)
    timed = dict(chunk=chunk, batched=True, lockstep=lockstep)
    gamma = float(problem.model.discount)
    model_params = problem.params
    root = jax.random.PRNGKey(seed)
    returns, lengths = [], []
    search_s = 0.0
    moves = trials = steps_total = exhausted = 0
    compile_s = 0.0
    compiled = False
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=num_episodes, desc=problem.name, unit="episode")
    for first in range(0, num_episodes, batch):
        b = min(batch, num_episodes - first)
        ep_keys = jax.vmap(lambda i: jax.random.fold_in(root, i))(jnp.arange(first, first + batch))
        state, bel = start_fn(ep_keys)
        alive = np.ones(batch, bool)
        alive[b:] = False
        ret = np.zeros(batch)
        length = np.zeros(batch, int)
        if not compiled:
            t0 = time.perf_counter()
            keys0 = jax.vmap(lambda k: jax.random.fold_in(k, 10**6))(ep_keys)
            if time_per_move is None:
                jax.block_until_ready(plan_fn(keys0, bel, model_params).action)
            else:
                st, w = sample_fn(keys0, bel)
                search_for_time(keys0, problem.model, params, model_params, st, w, 1e-3, **timed)
            compile_s = time.perf_counter() - t0
            compiled = True
        for t in range(problem.max_steps):
            if not alive.any():
                break
            keys_t = jax.vmap(lambda k, t=t: jax.random.fold_in(k, t))(ep_keys)
            plan_keys = jax.vmap(lambda k: jax.random.fold_in(k, 0))(keys_t)
            env_keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys_t)
            if time_per_move is None:
                t0 = time.perf_counter()
                out = plan_fn(plan_keys, bel, model_params)
                jax.block_until_ready(out.action)
                dt = time.perf_counter() - t0
            else:
                sk = jax.vmap(lambda k: jax.random.fold_in(k, 2))(plan_keys)
                t0 = time.perf_counter()
                st, w = sample_fn(sk, bel)
                out, _ = search_for_time(
                    plan_keys, problem.model, params, model_params, st, w, time_per_move, **timed
                )
                dt = time.perf_counter() - t0
            n_alive = int(alive.sum())
            search_s += dt
            moves += n_alive
            trials += int(np.sum(np.asarray(out.num_trials)[alive]))
            steps_total += int(np.sum(np.asarray(out.scenario_steps, np.int64)[alive]))
            exhausted += int(np.sum(np.asarray(out.capacity_exhausted)[alive]))
            state, bel, reward, terminal = env_fn(env_keys, state, bel, out.action, model_params)
            reward = np.asarray(reward, np.float64)
            ret += np.where(alive, gamma**t * reward, 0.0)
            length += alive
            alive &= ~np.asarray(terminal)
        returns.extend(ret[:b].tolist())
        lengths.extend(length[:b].tolist())
        if bar is not None:
            bar.update(b)
    if bar is not None:
        bar.close()
    return EpisodeResults(
        returns=np.asarray(returns),
        steps=np.asarray(lengths),
        search_seconds=search_s,
        episode_moves=moves,
        trials=trials,
        scenario_steps=steps_total,
        capacity_exhausted=exhausted,
        compile_seconds=compile_s,
        batch=batch,
    )
