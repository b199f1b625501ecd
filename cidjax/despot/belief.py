"""Weighted particle beliefs: scenario sampling for the search and a particle filter.

`ParticleBelief` holds P particles (a state pytree with leading axis P) and their weights.
`sample_scenarios` draws the K scenarios of a search (systematic resampling, as DESPOT's
`Belief::Sample`; with a proposal q over the particles it draws from q and returns the
importance weights p/q, IS-DESPOT's root weights). `update` is the particle filter: every
particle is simulated with the executed action, weighted by the observation likelihood
(or kept only when its simulated observation key matches), renormalised, resampled when
the effective sample size is low, and recovered (predicted particles, uniform weights) when
every particle is rejected. All functions are unbatched and jit/vmap-compatible.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cidjax.despot.base import Model, Params, State, check_array, model_random, raw_key
from cidjax.despot.tree import take_state


@struct.dataclass
class ParticleBelief:
    """P weighted particles (unbatched). states: pytree [P, ...]; weights: f32[P], sum 1."""

    states: State
    weights: jax.Array

    @property
    def num_particles(self) -> int:
        """P."""
        return self.weights.shape[-1]


@struct.dataclass
class UpdateInfo:
    """Diagnostics of one filter update: ess f32[] (before resampling), resampled bool[],
    recovered bool[] (every particle was rejected)."""

    ess: jax.Array
    resampled: jax.Array
    recovered: jax.Array


def systematic_indices(key: jax.Array, weights: jax.Array, num: int) -> jax.Array:
    """Systematic resampling: int32[num] particle indices with probability ~ weights."""
    w = jnp.maximum(weights.astype(jnp.float32), 0.0)
    cdf = jnp.cumsum(w / jnp.maximum(jnp.sum(w), 1e-30))
    u = (jax.random.uniform(key) + jnp.arange(num, dtype=jnp.float32)) / num
    idx = jnp.searchsorted(cdf, u, side="right")
    return jnp.minimum(idx, weights.shape[0] - 1).astype(jnp.int32)


def sample_scenarios(
    key: jax.Array,
    belief: ParticleBelief,
    num_scenarios: int,
    proposal: jax.Array | None = None,
) -> tuple[State, jax.Array]:
    """K scenarios (states [K, ...], weights f32[K] summing to 1) from a particle belief.

    proposal: optional f32[P] unnormalised proposal q over the particles; scenarios are then
    drawn from q and weighted by p/q (normalised). Without it, weights are uniform 1/K.
    """
    key = raw_key(key)
    p = belief.weights
    if proposal is None:
        idx = systematic_indices(key, p, num_scenarios)
        w = jnp.full((num_scenarios,), 1.0 / num_scenarios, jnp.float32)
    else:
        check_array(proposal, p.shape, jnp.floating, "sample_scenarios: proposal")
        q = jnp.maximum(proposal.astype(jnp.float32), 0.0)
        q = q / jnp.maximum(jnp.sum(q), 1e-30)
        pn = p / jnp.maximum(jnp.sum(p), 1e-30)
        idx = systematic_indices(key, q, num_scenarios)
        w = pn[idx] / jnp.maximum(q[idx], 1e-30)
        w = w / jnp.maximum(jnp.sum(w), 1e-30)
    return take_state(belief.states, idx), w


def update(
    key: jax.Array,
    model: Model,
    model_params: Params,
    belief: ParticleBelief,
    action: jax.Array,
    obs: jax.Array,
    resample_threshold: float = 0.5,
) -> tuple[ParticleBelief, UpdateInfo]:
    """One particle-filter step after executing `action` and observing `obs` (unbatched).

    key: a typed or raw PRNG key; model_params: the model's parameters (`Params`).
    Each particle is stepped with its own key (the true model `step`), weighted by
    `model.obs_likelihood` (or by the match of its observation key), renormalised; when the
    effective sample size falls below `resample_threshold * P` the particles are resampled
    (systematic) to uniform weights. If every weight is 0, the predicted particles are kept
    with uniform weights and `recovered` is set.
    """
    num = belief.num_particles
    step_key, resample_key = jax.random.split(raw_key(key))
    keys = jax.vmap(lambda k: model_random(model, k))(jax.random.split(step_key, num))
    action = jnp.asarray(action, jnp.int32)
    obs = jnp.asarray(obs, jnp.int32)
    step = jax.vmap(model.step, in_axes=(None, 0, None, 0))
    out = step(model_params, belief.states, action, keys)
    if model.obs_likelihood is not None:
        like = jax.vmap(model.obs_likelihood, in_axes=(None, 0, None, None))(
            model_params, out.state, action, obs
        )
    else:
        like = (out.obs == obs).astype(jnp.float32)
    w = belief.weights * like
    total = jnp.sum(w)
    recovered = ~(total > 0)
    w = jnp.where(recovered, jnp.full_like(w, 1.0 / num), w / jnp.maximum(total, 1e-30))
    ess = 1.0 / jnp.sum(w * w)
    resample = (ess < resample_threshold * num) & ~recovered
    idx = systematic_indices(resample_key, w, num)
    states = jax.tree_util.tree_map(
        lambda x: jnp.where(_expand(resample, x.ndim), x[idx], x), out.state
    )
    w = jnp.where(resample, jnp.full_like(w, 1.0 / num), w)
    return ParticleBelief(states, w), UpdateInfo(ess=ess, resampled=resample, recovered=recovered)


def _expand(flag: jax.Array, ndim: int) -> jax.Array:
    return jnp.reshape(flag, (1,) * ndim)
