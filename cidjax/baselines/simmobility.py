"""The SimMobilityST baseline (paper V-A-2): a MITSIM-style rule-based driver.

SimMobility's short-term simulator drives its cars with MITSIMLab's models (Yang and
Koutsopoulos 1996; Ahmed 1996/1999). This is that driver as an ego planner:

Car following by time-headway regime, `h = gap / v` to what is ahead (a lane end is a
stopped leader):
- `h < headway_lower_s`, emergency: `a = min(-normal_decel, a_lead - (v - v_lead)^2 /
  (2 gap))` when closing in, else `min(-normal_decel, a_lead - 0.25 normal_decel)`.
- `h > headway_upper_s`, free flow: toward the desired speed at `max_accel` (or
  `normal_decel` when above it); within the normal stopping distance `v^2 / (2
  normal_decel)` also no more than what reaches the leader's speed over the gap,
  `(v_lead^2 - v^2) / (2 gap)`.
- in between, car following (Herman et al.'s general GM model as estimated by Ahmed):
  `a = alpha v^beta / gap^gamma |v_lead - v|^lambda`, with the `cf_accel` parameters when
  the leader is faster and `cf_decel` (alpha < 0) when it is slower.
While changing lanes the leader of the target lane constrains it too (MITSIM's
yielding rate). The result is clipped to [-max_decel, max_accel].

Lane changing by gap acceptance (Ahmed's model): a change to a side lane is possible when
both the lead gap and the lag gap there exceed their critical gaps
`G = max(min_critical_gap_m, exp(beta0 + beta_dv dv + beta_dv_neg min(0, dv) +
beta_dv_pos max(0, dv) + gap_noise_scale sigma eps))`, `dv` = (lead or lag speed) -
ego speed, `eps ~ N(0, 1)` from the key (MITSIM draws it per evaluation).
- Mandatory (within `mandatory_distance_m` of the goal while not in the destination
  lane, or of a drop of the current lane): toward the destination lane with the `mlc_*`
  gaps; while no gap is accepted, brake to stop `wait_margin_m` before the point.
- Discretionary (otherwise): only when dissatisfied (gap ahead < `satisfied_gap_m` and
  slower than desired by more than `speed_indifference`), to a side whose lead gap is
  larger and whose leader is faster than the current one, with the `dlc_*` gaps; both
  possible -> the larger lead gap (the destination side on ties).
No change while one is under way or within `min_time_between_changes_s` of the last,
nor into a lane that does not exist or drops within `min_lane_room_m`.

It commands `TARGET_SPEED = v + a * command_horizon_s` (the world's ego reaches a target
speed over its longitudinal horizon, so the commanded acceleration is about `a`) and
ignores the inferred beliefs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cidjax.baselines import common
from cidjax.baselines.common import CURRENT, LEFT, RIGHT, BaselineState
from cidjax.baselines.config import SimMobilityConfig, baseline_factory
from cidjax.interface import EgoCommand
from cidjax.planning import PlannerInputs, check_input_shapes
from cidjax.road import Road
from cidjax.trajectory import NO_LEADER_GAP
from cidjax.types import Action

FREE_FLOW, CAR_FOLLOWING, EMERGENCY = 0, 1, 2
"""Car-following regime codes reported in `info["regime"]`."""

_MIN_SPEED = 0.1  # m/s under which the time headway is taken as infinite
_MIN_GAP = 0.1  # m


def car_following_accel(cfg: SimMobilityConfig, v, gap, v_lead, a_lead, v_des):
    """(accel m/s^2, regime int32) of MITSIM's headway-regime car following. Broadcasts."""
    g = jnp.maximum(gap, _MIN_GAP)
    headway = jnp.where(v > _MIN_SPEED, g / jnp.maximum(v, _MIN_SPEED), jnp.inf)
    dv = v_lead - v

    closing = a_lead - dv**2 / (2.0 * g)
    opening = a_lead - 0.25 * cfg.normal_decel
    emergency = jnp.minimum(-cfg.normal_decel, jnp.where(dv < 0, closing, opening))
    emergency = jnp.where(gap <= _MIN_GAP, -cfg.max_decel, emergency)

    free = jnp.clip((v_des - v) / cfg.command_horizon_s, -cfg.normal_decel, cfg.max_accel)
    normal_stop = jnp.maximum(v**2 / (2.0 * cfg.normal_decel), cfg.min_response_distance_m)
    approach = (v_lead**2 - v**2) / (2.0 * g)
    free = jnp.where(gap < normal_stop, jnp.minimum(free, approach), free)

    alpha_p, beta_p, gamma_p, lam_p = cfg.cf_accel
    alpha_m, beta_m, gamma_m, lam_m = cfg.cf_decel
    speed = jnp.maximum(v, 0.0)
    mag = jnp.abs(dv)
    follow = jnp.where(
        dv >= 0,
        alpha_p * speed**beta_p / g**gamma_p * mag**lam_p,
        alpha_m * speed**beta_m / g**gamma_m * mag**lam_m,
    )
    regime = jnp.where(
        headway < cfg.headway_lower_s,
        EMERGENCY,
        jnp.where(headway > cfg.headway_upper_s, FREE_FLOW, CAR_FOLLOWING),
    ).astype(jnp.int32)
    accel = jnp.where(regime == EMERGENCY, emergency, jnp.where(regime == FREE_FLOW, free, follow))
    # Never faster than desired, whatever the regime.
    accel = jnp.minimum(accel, jnp.maximum((v_des - v) / cfg.command_horizon_s, -cfg.max_decel))
    return jnp.clip(accel, -cfg.max_decel, cfg.max_accel), regime


def critical_gap(cfg: SimMobilityConfig, params, dv, eps):
    """Ahmed's critical gap (m) for parameters `params` (`GAP_PARAMETER_NAMES`), speed
    difference `dv` m/s (other - ego) and standard normal `eps`. Broadcasts."""
    beta0, beta_dv, beta_neg, beta_pos, sigma = params
    log_gap = (
        beta0
        + beta_dv * dv
        + beta_neg * jnp.minimum(dv, 0.0)
        + beta_pos * jnp.maximum(dv, 0.0)
        + cfg.gap_noise_scale * sigma * eps
    )
    return jnp.maximum(jnp.exp(jnp.clip(log_gap, -4.0, 6.0)), cfg.min_critical_gap_m)


def brake_to_stop(v, distance, max_decel):
    """m/s^2 that stops from `v` m/s within `distance` m (clipped to -max_decel)."""
    a = -(v**2) / (2.0 * jnp.maximum(distance, _MIN_GAP))
    return jnp.where(distance > _MIN_GAP, jnp.maximum(a, -max_decel), -max_decel)


@dataclasses.dataclass(frozen=True)
class SimMobilityPlanner:
    """`cidjax.planning.Planner` of the SimMobility-like MITSIM driver."""

    config: SimMobilityConfig

    def init(self, road: Road) -> BaselineState:
        """Per-episode state: time of the last lane change (none yet)."""
        del road
        return common.initial_state()

    def act(
        self, key: jax.Array, planner_state: BaselineState, inputs: PlannerInputs
    ) -> tuple[EgoCommand, BaselineState, dict[str, jax.Array]]:
        """One decision (unbatched; jit/vmap the call). `key` draws the gap noise.

        info: `accel` f32[] m/s^2, `target_speed` f32[] m/s, `regime` int32[]
        (FREE_FLOW / CAR_FOLLOWING / EMERGENCY), `front_gap` f32[] m, `mandatory` bool[],
        `critical_lead_gap`, `critical_lag_gap` f32[3] m, `gap_accepted` bool[3] (per
        side: right, current, left; current is always False).
        """
        check_input_shapes(inputs)
        cfg, obs, road = self.config, inputs.obs, inputs.obs.road
        s = common.surroundings(inputs, cfg.lane_margin_m, cfg.lateral_lookahead_s)
        v = obs.speed[0]
        x0 = obs.x[0]
        v_des = cfg.desired_speed_factor * road.speed_limit

        # --- car following, current lane and (while changing) the target lane ---
        gap, v_lead, a_lead = common.front_obstacle(s, CURRENT)
        accel, regime = car_following_accel(cfg, v, gap, v_lead, a_lead, v_des)
        t_gap, t_speed, t_accel = common.front_obstacle(s, common.target_side(obs, s))
        t_a, t_regime = car_following_accel(cfg, v, t_gap, t_speed, t_accel, v_des)
        use_target = s.changing & (t_a < accel)
        accel = jnp.where(use_target, t_a, accel)
        regime = jnp.where(use_target, t_regime, regime)

        # --- mandatory lane change: toward the destination, or off a dropping lane ---
        dest = common.destination_side(obs, s)
        to_goal = road.goal_x - x0
        drop = s.room[CURRENT]
        drop_side = jnp.where(dest != CURRENT, dest, jnp.where(s.exists[LEFT], LEFT, RIGHT))
        mlc_dest = (dest != CURRENT) & (to_goal < cfg.mandatory_distance_m) & (to_goal > 0)
        mlc_drop = drop < cfg.mandatory_distance_m
        mandatory = mlc_dest | mlc_drop
        mlc_side = jnp.where(mlc_dest, dest, drop_side)

        # --- gap acceptance on both sides ---
        eps = jax.random.normal(key, (2, 3))
        no_lead = s.lead_gap >= NO_LEADER_GAP
        no_lag = s.lag_gap >= NO_LEADER_GAP
        dv_lead = jnp.where(no_lead, 0.0, s.lead_speed - v)
        dv_lag = jnp.where(no_lag, 0.0, s.lag_speed - v)
        lead_params = jnp.where(mandatory, jnp.asarray(cfg.mlc_lead), jnp.asarray(cfg.dlc_lead))
        lag_params = jnp.where(mandatory, jnp.asarray(cfg.mlc_lag), jnp.asarray(cfg.dlc_lag))
        crit_lead = critical_gap(cfg, tuple(lead_params), dv_lead, eps[0])
        crit_lag = critical_gap(cfg, tuple(lag_params), dv_lag, eps[1])
        accepted = (
            s.exists
            & (s.room >= cfg.min_lane_room_m)
            & (s.lead_gap > crit_lead)
            & (s.lag_gap > crit_lag)
        )
        accepted = accepted.at[CURRENT].set(False)

        # --- discretionary lane change ---
        dissatisfied = (gap < cfg.satisfied_gap_m) & (v_lead < v_des - cfg.speed_indifference)
        side_gap, side_speed, _ = jax.vmap(lambda k: common.front_obstacle(s, k))(jnp.arange(3))
        side_speed = jnp.where(common.nothing_ahead(side_gap), v_des, side_speed)
        front_speed = jnp.where(common.nothing_ahead(gap), v_des, v_lead)
        better = (side_gap > gap) & (side_speed > front_speed)
        options = accepted & better
        prefer_left = (side_gap[LEFT] > side_gap[RIGHT]) | (
            (side_gap[LEFT] == side_gap[RIGHT]) & (dest == LEFT)
        )
        dlc_side = jnp.where(
            options[LEFT] & options[RIGHT],
            jnp.where(prefer_left, LEFT, RIGHT),
            jnp.where(options[LEFT], LEFT, jnp.where(options[RIGHT], RIGHT, CURRENT)),
        )
        dlc_side = jnp.where(dissatisfied, dlc_side, CURRENT)

        mlc_go = accepted[mlc_side]
        side = jnp.where(mandatory, jnp.where(mlc_go, mlc_side, CURRENT), dlc_side)
        may_change = (~s.changing) & (
            obs.time_s - planner_state.last_change_s >= cfg.min_time_between_changes_s
        )
        side = jnp.where(may_change, side, CURRENT)

        # --- waiting for a mandatory gap: stop before the goal / the drop ---
        waiting = mandatory & (side == CURRENT) & ~s.changing
        must_change_at = jnp.where(mlc_dest, to_goal - 0.5 * obs.length[0], drop)
        wait_dist = must_change_at - cfg.wait_margin_m
        normal_stop = jnp.maximum(v**2 / (2.0 * cfg.normal_decel), cfg.min_response_distance_m)
        a_wait = jnp.where(
            waiting & (wait_dist < normal_stop),
            brake_to_stop(v, wait_dist, cfg.max_decel),
            cfg.max_accel,
        )
        accel = jnp.minimum(accel, a_wait)

        target_speed = jnp.clip(v + accel * cfg.command_horizon_s, 0.0, v_des)
        action = common.side_action(side)
        changed = action != Action.LANE_KEEP
        new_state = BaselineState(
            last_change_s=jnp.where(changed, obs.time_s, planner_state.last_change_s)
        )
        info = {
            "accel": jnp.asarray(accel, jnp.float32),
            "target_speed": jnp.asarray(target_speed, jnp.float32),
            "regime": regime,
            "front_gap": jnp.asarray(gap, jnp.float32),
            "mandatory": mandatory,
            "critical_lead_gap": crit_lead,
            "critical_lag_gap": crit_lag,
            "gap_accepted": accepted,
        }
        return common.speed_command(action, target_speed), new_state, info


make_simmobility_planner = baseline_factory(SimMobilityPlanner, SimMobilityConfig, "simmobility")
