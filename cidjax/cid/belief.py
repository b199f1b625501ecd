"""Initial belief per decision (paper IV-B-6): K scenarios sampled from the inferred beliefs.

Each exo-vehicle's intent is drawn from `intent_probs` (the intent LSTM) and its style from
`style_probs` (the Bayes-filtered style LSTM), independently per vehicle. With importance
sampling the styles are drawn from a proposal that moves `style_mix` of the mass onto the
erratic styles *within the belief's support* (q = (1 - mix) p + mix p 1[erratic] / P(erratic));
each scenario then carries the weight prod_i p(style_i) / q(style_i), so that weighted
averages over scenarios stay unbiased while erratic (rare, dangerous) drivers are sampled
more often. Beliefs with no erratic mass (or all of it) are left as they are.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cidjax.cid.config import CIDConfig
from cidjax.cid.model import MAX_EXO_LATERAL_SPEED, CIDParams, CIDState, StyleParams, initial_state
from cidjax.interface import nearest_vehicle_indices
from cidjax.planning import PlannerInputs
from cidjax.types import STEP_SECONDS, Style

ERRATIC = jnp.array([False, True, True, True])
"""Which `Style` codes are erratic."""


_OBS_VEHICLE_FIELDS = ("x", "y", "heading", "speed", "accel", "length", "width", "valid")


def nearest_vehicles(inputs: PlannerInputs, max_exo: int) -> PlannerInputs:
    """The ego and its `max_exo` nearest valid exo-vehicles (by centre distance), V' =
    max_exo + 1 rows in order ego, nearest, ... (absent ones stay invalid).

    The planner's cost grows with V^2 (leader search) and the world may carry many
    vehicle slots; the model only needs the neighbourhood. Unchanged when V <= max_exo + 1.
    """
    v = inputs.obs.x.shape[0]
    if v <= max_exo + 1:
        return inputs
    obs = inputs.obs
    index = nearest_vehicle_indices(obs, max_exo + 1)
    obs = obs.replace(**{f: getattr(obs, f)[index] for f in _OBS_VEHICLE_FIELDS})
    return inputs.replace(
        obs=obs,
        history_x=inputs.history_x[:, index],
        history_y=inputs.history_y[:, index],
        history_valid=inputs.history_valid[:, index],
        intent_probs=inputs.intent_probs[index],
        style_probs=inputs.style_probs[index],
    )


def erratic_beliefs(style_probs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(P(longitudinally erratic), P(laterally erratic)), f32[V] each, from f32[V, 4]."""
    lon = style_probs[:, Style.LONGITUDINALLY_ERRATIC] + style_probs[:, Style.BOTH_ERRATIC]
    lat = style_probs[:, Style.LATERALLY_ERRATIC] + style_probs[:, Style.BOTH_ERRATIC]
    return lon, lat


def make_params(
    config: CIDConfig,
    inputs: PlannerInputs,
    style_probs: jax.Array,
    use_importance: bool | jax.Array | None = None,
) -> CIDParams:
    """The per-decision `CIDParams` from the observation, the style belief f32[V, 4],
    the per-style values of `config.predictor` (`StyleParams`) and whether the search
    uses importance sampling (default `config.use_importance`; a traced bool[] lets
    IS-DESPOT and plain DESPOT share a program)."""
    obs = inputs.obs
    lon, lat = erratic_beliefs(style_probs)
    valid = jnp.asarray(obs.valid, bool)
    return CIDParams(
        road=obs.road,
        length=obs.length,
        width=obs.width,
        valid=valid,
        lon_erratic=jnp.where(valid, lon, 0.0).at[0].set(0.0),
        lat_erratic=jnp.where(valid, lat, 0.0).at[0].set(0.0),
        desired_speed=jnp.minimum(obs.speed, obs.road.speed_limit).at[0].set(obs.road.speed_limit),
        style=StyleParams.of(config),
        use_importance=jnp.asarray(
            config.use_importance if use_importance is None else use_importance, bool
        ),
    )


def style_proposal(config: CIDConfig, style_probs: jax.Array) -> jax.Array:
    """q over styles f32[V, 4]: `style_mix` of the mass moved onto the erratic styles."""
    erratic_mass = jnp.sum(jnp.where(ERRATIC, style_probs, 0.0), -1, keepdims=True)
    within = jnp.where(ERRATIC, style_probs, 0.0) / jnp.maximum(erratic_mass, 1e-12)
    q = (1.0 - config.proposal.style_mix) * style_probs + config.proposal.style_mix * within
    degenerate = (erratic_mass <= 1e-6) | (erratic_mass >= 1.0 - 1e-6)
    return jnp.where(degenerate, style_probs, q)


def observed_kinematics(inputs: PlannerInputs):
    """(x, y, speed, accel, lat_speed, lat_accel) f32[V] from the observation and history.

    The ego's lateral speed/acceleration are observed; an exo-vehicle's lateral speed is
    the finite difference of its last two history poses (0 when not both observed),
    clipped to +-`MAX_EXO_LATERAL_SPEED`, and its lateral acceleration is taken as 0.
    """
    obs = inputs.obs
    both = inputs.history_valid[-1] & inputs.history_valid[-2]
    vy = (inputs.history_y[-1] - inputs.history_y[-2]) / STEP_SECONDS
    vy = jnp.clip(jnp.where(both, vy, 0.0), -MAX_EXO_LATERAL_SPEED, MAX_EXO_LATERAL_SPEED)
    lat_speed = vy.at[0].set(obs.ego_lateral_speed)
    lat_accel = jnp.zeros_like(vy).at[0].set(obs.ego_lateral_accel)
    return obs.x, obs.y, obs.speed, obs.accel, lat_speed, lat_accel


def root_state(inputs: PlannerInputs, params: CIDParams, intent, style) -> CIDState:
    """The root `CIDState` for one hidden assignment `intent`, `style` (int32[V])."""
    x, y, speed, accel, lat_speed, lat_accel = observed_kinematics(inputs)
    hist_x = jnp.where(inputs.history_valid, inputs.history_x, x[None])
    hist_y = jnp.where(inputs.history_valid, inputs.history_y, y[None])
    return initial_state(
        params,
        x,
        y,
        speed,
        accel,
        lat_speed,
        lat_accel,
        inputs.obs.ego_target_lane,
        hist_x,
        hist_y,
        intent,
        style,
    )


def sample_scenarios(
    key: jax.Array,
    config: CIDConfig,
    inputs: PlannerInputs,
    params: CIDParams,
    intent_probs: jax.Array,
    style_probs: jax.Array,
    use_importance: bool | jax.Array,
) -> tuple[CIDState, jax.Array]:
    """K = `config.search.num_scenarios` root scenarios (a `CIDState` with leading axis K) and
    their weights f32[K]: p/q of each scenario's styles divided by K (their sum is 1 in
    expectation; exactly 1/K each without importance sampling)."""
    k = config.search.num_scenarios
    k_intent, k_style = jax.random.split(key)
    log_pi = jnp.log(jnp.maximum(intent_probs, 1e-30))
    intent = jax.random.categorical(k_intent, log_pi, axis=-1, shape=(k, intent_probs.shape[0]))
    q = jnp.where(use_importance, style_proposal(config, style_probs), style_probs)
    style = jax.random.categorical(
        k_style, jnp.log(jnp.maximum(q, 1e-30)), axis=-1, shape=(k, style_probs.shape[0])
    )
    exo = params.valid.at[0].set(False)
    p_s = jnp.take_along_axis(style_probs[None], style[..., None], -1)[..., 0]
    q_s = jnp.take_along_axis(q[None], style[..., None], -1)[..., 0]
    log_w = jnp.sum(jnp.where(exo[None], jnp.log(p_s) - jnp.log(q_s), 0.0), -1)
    weights = jnp.exp(log_w) / k
    intent = jnp.where(exo[None], intent, 0).astype(jnp.int32)
    style = jnp.where(exo[None], style, 0).astype(jnp.int32)
    states = jax.vmap(lambda i, s: root_state(inputs, params, i, s))(intent, style)
    return states, weights
