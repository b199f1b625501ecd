"""A planner of your own in cidjax's closed-loop evaluation: a style-aware car follower.

A planner is a frozen dataclass with `init(road)` and `act(key, state, inputs)`
(`cidjax.planning`, docs/cid.md); registering it under a name makes it one of the
planners `cidjax evaluate` compares, on the same episodes as the others:

    cidjax evaluate --plugin examples/custom_planner.py \\
        --planners cautious-follower,reactive,cid --suite scenario-2 --episodes 10 --seed 0

This one never changes lanes. It follows the car ahead in its lane with the world's TTC
speed rule (paper eq. 3/4) and a safe distance that grows with the probability the
Bayes filter gives that car of being erratic (`inputs.style_probs`): the belief-driven
part of CID's speed rule, without the search. It is a template, not a good planner: it
waits behind a slow car for ever and misses a destination lane it does not start in.
`cidjax replay RUN --planner cautious-follower --episode 0 --plugin
examples/custom_planner.py` animates one of its episodes.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from cidjax import road as rd
from cidjax import trajectory as tj
from cidjax.interface import EgoCommand, SpeedMode
from cidjax.planning import PlannerInputs, check_input_shapes, register_planner
from cidjax.road import Road
from cidjax.types import Action, Style


@dataclasses.dataclass(frozen=True)
class CautiousFollower:
    """Lane keeping; d_safe = `base_gap_m` + `erratic_gap_m` x P(leader is erratic)."""

    base_gap_m: float = 6.0
    erratic_gap_m: float = 14.0

    def init(self, road: Road) -> tuple:
        """Stateless: the per-episode state is an empty pytree."""
        del road
        return ()

    def act(
        self, key: jax.Array, planner_state: tuple, inputs: PlannerInputs
    ) -> tuple[EgoCommand, tuple, dict[str, jax.Array]]:
        """One decision (unbatched; the evaluation jits and vmaps it)."""
        del key
        check_input_shapes(inputs)
        obs = inputs.obs
        lanes = rd.lane_index(obs.road, obs.y)
        others = obs.valid & (jnp.arange(obs.x.shape[-1]) != 0)
        leader = tj.find_leader_in_lane(
            obs.x[0], obs.length[0], lanes[0], obs.x, obs.length, lanes, obs.speed, others
        )
        p_normal = inputs.style_probs[jnp.maximum(leader.index, 0), Style.NORMAL]
        p_erratic = jnp.where(leader.index >= 0, 1.0 - p_normal, 0.0)
        d_safe = self.base_gap_m + self.erratic_gap_m * p_erratic
        command = EgoCommand(
            action=jnp.int32(Action.LANE_KEEP),
            speed_mode=jnp.int32(SpeedMode.SAFE_DISTANCE),
            speed_value=jnp.asarray(d_safe, jnp.float32),
        )
        info = {"d_safe": command.speed_value, "p_leader_erratic": p_erratic.astype(jnp.float32)}
        return command, planner_state, info


def make_cautious_follower(**overrides: Any) -> CautiousFollower:
    """The factory `make_planner("cautious-follower", **overrides)` calls (overrides:
    `CautiousFollower` fields, e.g. from an evaluation YAML's `planner_overrides`)."""
    return CautiousFollower(**overrides)


register_planner("cautious-follower", make_cautious_follower)
