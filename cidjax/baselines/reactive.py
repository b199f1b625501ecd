"""The Reactive-Controller baseline (paper V-A-1): rules on distances to neighbours.

Like the reactive controller of Bai et al. (ICRA 2015) that the paper cites, it has no
model of the others; it reacts to the current gaps only:

- Speed, from the gap `g` to what is ahead of the ego in its lane (and in its target
  lane while changing; a lane end counts as a stopped car): `g < stop_gap_m` -> stop;
  `g < near` -> slow down at `brake_decel`; `g >= far` -> speed up at `accel` to the
  desired speed; in between keep the current speed. `near`/`far` grow with the speed
  (`*_gap_m + *_headway_s * v`).
- Within `destination_stop_distance_m` of the goal per lane still to cross, the goal is
  a stopped obstacle in the ego's lane too (slow down, wait for a gap to the
  destination lane rather than pass the goal in a wrong lane).
- Lane: when blocked (short gap and slower than desired) change to a side lane that is
  clear ahead and behind and has more room ahead than the current lane: toward the
  destination lane first, else left, else right. When not blocked and not in the
  destination lane, move toward it whenever that side is clear and not blocked itself.
  Never while a change is under way or within `min_time_between_changes_s` of the last
  one; never into a lane that does not exist or drops within `min_lane_room_m`.

It sets its own speed (`SpeedMode.TARGET_SPEED`) and ignores the inferred beliefs.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax.baselines import common
from cidjax.baselines.common import CURRENT, LEFT, RIGHT, BaselineState
from cidjax.baselines.config import ReactiveConfig, baseline_factory
from cidjax.interface import EgoCommand
from cidjax.planning import PlannerInputs, check_input_shapes
from cidjax.road import Road
from cidjax.types import Action


@dataclasses.dataclass(frozen=True)
class ReactivePlanner:
    """`cidjax.planning.Planner` of the reactive controller (static settings only)."""

    config: ReactiveConfig

    def init(self, road: Road) -> BaselineState:
        """Per-episode state: time of the last lane change (none yet)."""
        del road
        return common.initial_state()

    def act(
        self, key: jax.Array, planner_state: BaselineState, inputs: PlannerInputs
    ) -> tuple[EgoCommand, BaselineState, dict[str, jax.Array]]:
        """One decision (unbatched; jit/vmap the call). `key` is unused (deterministic).

        info: `target_speed` f32[] m/s, `front_gap` f32[] m, `blocked` bool[],
        `side_clear` bool[3] (right, current, left; current is always False).
        """
        del key
        check_input_shapes(inputs)
        cfg, obs = self.config, inputs.obs
        s = common.surroundings(inputs, cfg.lane_margin_m, cfg.lateral_lookahead_s)
        v = obs.speed[0]
        v_des = cfg.desired_speed_factor * obs.road.speed_limit

        gap, front_speed, _ = common.front_obstacle(s, CURRENT)
        dest = common.destination_side(obs, s)
        to_goal = obs.road.goal_x - obs.x[0] - 0.5 * obs.length[0]
        lanes_to_go = rd.lanes_to_destination(obs.road, obs.y[0])
        goal_ahead = (to_goal > 0) & (to_goal < cfg.destination_stop_distance_m * lanes_to_go)
        front_speed = jnp.where(goal_ahead & (to_goal < gap), 0.0, front_speed)
        gap = jnp.where(goal_ahead, jnp.minimum(gap, to_goal), gap)
        t_gap, t_speed, _ = common.front_obstacle(s, common.target_side(obs, s))
        nearer = s.changing & (t_gap < gap)
        gap = jnp.where(nearer, t_gap, gap)
        front_speed = jnp.where(nearer, t_speed, front_speed)

        near = cfg.near_gap_m + cfg.near_headway_s * v
        far = cfg.far_gap_m + cfg.far_headway_s * v
        horizon = cfg.command_horizon_s
        slower = jnp.maximum(v - cfg.brake_decel * horizon, 0.0)
        faster = jnp.minimum(v + cfg.accel * horizon, v_des)
        target_speed = jnp.where(
            gap < cfg.stop_gap_m,
            0.0,
            jnp.where(gap < near, slower, jnp.where(gap >= far, faster, jnp.minimum(v, v_des))),
        )

        blocked = (gap < cfg.block_gap_m + cfg.block_headway_s * v) & (
            front_speed < v_des - cfg.speed_margin
        )
        side_lead, _, _ = jax.vmap(lambda k: common.front_obstacle(s, k))(jnp.arange(3))
        closing = jnp.maximum(s.lag_speed - v, 0.0)
        clear = (
            s.exists
            & (s.room >= cfg.min_lane_room_m)
            & (side_lead >= cfg.side_lead_gap_m + cfg.side_lead_headway_s * v)
            & (
                s.lag_gap
                >= cfg.side_lag_gap_m
                + cfg.side_lag_time_gap_s * s.lag_speed
                + cfg.side_lag_headway_s * closing
            )
        )
        clear = clear.at[CURRENT].set(False)
        escape = clear & (side_lead > gap)
        side_blocked = side_lead < cfg.block_gap_m + cfg.block_headway_s * v
        may_change = (~s.changing) & (
            obs.time_s - planner_state.last_change_s >= cfg.min_time_between_changes_s
        )
        # Blocked: destination side, else left, else right, among the escapes.
        escape_side = jnp.where(
            escape[dest] & (dest != CURRENT),
            dest,
            jnp.where(escape[LEFT], LEFT, jnp.where(escape[RIGHT], RIGHT, CURRENT)),
        )
        back_home = (
            cfg.return_to_destination & (dest != CURRENT) & clear[dest] & ~side_blocked[dest]
        )
        side = jnp.where(blocked, escape_side, jnp.where(back_home, dest, CURRENT))
        side = jnp.where(may_change, side, CURRENT)
        action = common.side_action(side)
        changed = action != Action.LANE_KEEP
        new_state = BaselineState(
            last_change_s=jnp.where(changed, obs.time_s, planner_state.last_change_s)
        )
        info = {
            "target_speed": jnp.asarray(target_speed, jnp.float32),
            "front_gap": jnp.asarray(gap, jnp.float32),
            "blocked": blocked,
            "side_clear": clear,
        }
        return common.speed_command(action, target_speed), new_state, info


make_reactive_planner = baseline_factory(ReactivePlanner, ReactiveConfig, "reactive")
