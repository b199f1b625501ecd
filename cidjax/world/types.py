"""Contracts of the world: what planners send it, what it shows them, what it records.

All pytrees are `flax.struct.dataclass`es of arrays, unbatched (a leading batch axis comes
from `jax.vmap`). `V` is the static maximum number of vehicles; index 0 is the ego.
Shapes and units are in each field's comment (docs/architecture.md is the contract).
"""

from __future__ import annotations

import enum

import flax.struct
import jax

from cidjax.road import Road


class Outcome(enum.IntEnum):
    """How an episode ended (RUNNING while it has not)."""

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    MISSED_DESTINATION = 3
    TIMEOUT = 4


@flax.struct.dataclass
class DriverParams:
    """Per-vehicle driver parameters, sampled at reset from the style config ranges.

    All f32[V]. IDM (Treiber): `desired_speed` m/s, `time_headway` s, `min_gap` m,
    `max_accel` m/s^2, `comfort_decel` m/s^2. MOBIL: `politeness` [-], `lc_threshold`
    m/s^2 (inf: never, `ScenarioParams.keeps_lane`), `safe_decel` m/s^2, `lc_duration` s
    (normal lane change).
    Lateral tracking: `lat_omega` rad/s (natural frequency of the lateral controller).
    Longitudinally erratic: `lon_event_rate` 1/s, `lon_brake` m/s^2 (> 0, hard braking),
    `lon_boost` m/s^2 (hard acceleration), `lon_speed_lo`, `lon_speed_hi` (fractions of
    `desired_speed` between which its target speed jumps). Laterally erratic:
    `osc_amplitude` m, `osc_frequency` Hz, `lat_event_rate` 1/s, `abort_prob` [-],
    `err_lc_duration` s, `err_lat_omega` rad/s. `intensity` [-] scales the erratic
    magnitudes and rates. Human variability (`cidjax.world.drivers.human`; zero when off):
    `lane_bias` m (offset from the lane centre, + = left), `wander_std` m,
    `accel_noise_std` m/s^2.
    """

    desired_speed: jax.Array
    time_headway: jax.Array
    min_gap: jax.Array
    max_accel: jax.Array
    comfort_decel: jax.Array
    politeness: jax.Array
    lc_threshold: jax.Array
    safe_decel: jax.Array
    lc_duration: jax.Array
    lat_omega: jax.Array
    lon_event_rate: jax.Array
    lon_brake: jax.Array
    lon_boost: jax.Array
    lon_speed_lo: jax.Array
    lon_speed_hi: jax.Array
    osc_amplitude: jax.Array
    osc_frequency: jax.Array
    lat_event_rate: jax.Array
    abort_prob: jax.Array
    err_lc_duration: jax.Array
    err_lat_omega: jax.Array
    intensity: jax.Array
    lane_bias: jax.Array
    wander_std: jax.Array
    accel_noise_std: jax.Array


@flax.struct.dataclass
class ScenarioParams:
    """The initial conditions of one episode: what `reset` starts from (unbatched).

    Built and validated on the host by `cidjax.world.scenarios`; stacked along a leading
    axis for suites. V slots, index 0 = ego.

    Attributes:
        road: the road.
        x, y, speed: f32[V] m, m, m/s (initial centre and longitudinal speed).
        length, width: f32[V] m.
        valid: bool[V] slot used.
        style, style_after: int32[V] `Style` codes; switch_time_s f32[V] s (inf = never).
        desired_speed: f32[V] m/s (NaN: sample from the normal range x speed limit).
        intensity: f32[V] scale of the erratic magnitudes and rates (1 = as configured).
        keeps_lane: bool[V] drivers that never start a lane change of their own (MOBIL's
            decisions; erratic manoeuvres are unchanged): a queue waiting for an exit.
    """

    road: Road
    x: jax.Array
    y: jax.Array
    speed: jax.Array
    length: jax.Array
    width: jax.Array
    valid: jax.Array
    style: jax.Array
    style_after: jax.Array
    switch_time_s: jax.Array
    desired_speed: jax.Array
    intensity: jax.Array
    keeps_lane: jax.Array


@flax.struct.dataclass
class WorldState:
    """The full state of one episode (unbatched). V vehicles, index 0 = ego.

    Kinematics (f32[V]): `x`, `y` m (centre), `heading` rad, `speed` m/s (longitudinal,
    dx/dt), `accel` m/s^2 (d speed/dt), `lat_speed` m/s (dy/dt), `lat_accel` m/s^2.
    Body: `length`, `width` f32[V] m; `valid` bool[V].
    Ground truth: `intent`, `style` int32[V]; a vehicle switches to `style_after` at
    `switch_time_s` (inf = never).
    Exo lateral plan: `lc_from_y`, `lc_to_y` f32[V] m (a lane change's reference goes
    from one to the other), `lc_elapsed`, `lc_duration` f32[V] s, `lc_active` bool[V],
    `lc_cooldown` f32[V] s (time before the next discretionary change), `osc_phase`
    f32[V] rad (in-lane oscillation of laterally erratic drivers).
    `lc_abort_at` f32[V] s: elapsed time at which the current change turns back (inf =
    never; only laterally erratic drivers abort).
    Exo erratic longitudinal: `err_mode` int32[V] (0 speed jump, 1 hard brake, 2 hard
    acceleration), `err_timer` f32[V] s (time left in the current manoeuvre),
    `err_target_speed` f32[V] m/s.
    Human variability (`cidjax.world.drivers.human`; zero / inf when off): `lat_wander`
    f32[V] m (the in-lane wander), `lat_offset` f32[V] m (the offset from the lane-change
    reference now applied: bias + wander, bounded and rate-limited), `accel_noise` f32[V]
    m/s^2, `lc_pause_at` f32[V] s (elapsed time at which the current lane change pauses,
    inf = never), `lc_pause_left` f32[V] s (pause still to come).
    Ego: `ego_target_lane` int32[] (see `cidjax.world.ego`).
    Episode: `time_s` f32[], `step` int32[], `collided` bool[V] (ever overlapped
    anything), `outcome` int32[] (`Outcome`), `travel_time_s` f32[] s (time at the end,
    0 while running).
    """

    road: Road
    time_s: jax.Array
    step: jax.Array
    x: jax.Array
    y: jax.Array
    heading: jax.Array
    speed: jax.Array
    accel: jax.Array
    lat_speed: jax.Array
    lat_accel: jax.Array
    length: jax.Array
    width: jax.Array
    valid: jax.Array
    intent: jax.Array
    style: jax.Array
    style_after: jax.Array
    switch_time_s: jax.Array
    driver: DriverParams
    lc_from_y: jax.Array
    lc_to_y: jax.Array
    lc_elapsed: jax.Array
    lc_duration: jax.Array
    lc_active: jax.Array
    lc_cooldown: jax.Array
    lc_abort_at: jax.Array
    osc_phase: jax.Array
    err_mode: jax.Array
    err_timer: jax.Array
    err_target_speed: jax.Array
    lat_wander: jax.Array
    lat_offset: jax.Array
    accel_noise: jax.Array
    lc_pause_at: jax.Array
    lc_pause_left: jax.Array
    ego_target_lane: jax.Array
    collided: jax.Array
    outcome: jax.Array
    travel_time_s: jax.Array

    @property
    def done(self) -> jax.Array:
        """bool[]: the episode has ended."""
        return self.outcome != Outcome.RUNNING


@flax.struct.dataclass
class StepReport:
    """What one `step` reports besides the new state (all unbatched scalars unless noted).

    Attributes:
        outcome: int32[] `Outcome` after the step (RUNNING while not done).
        done: bool[] episode over after this step.
        alive: bool[] the episode was running when this step started (False: the step was
            a no-op on a finished episode).
        ego_collision: bool[] the ego overlapped a vehicle during this step.
        exo_collision: bool[] two exo-vehicles overlapped during this step.
        collided: bool[V] which vehicles overlapped something during this step.
        action_executed: bool[] the road allowed the commanded action.
    """

    outcome: jax.Array
    done: jax.Array
    alive: jax.Array
    ego_collision: jax.Array
    exo_collision: jax.Array
    collided: jax.Array
    action_executed: jax.Array


@flax.struct.dataclass
class EpisodeRecord:
    """One episode, step by step (t = 0 is the reset state; T = num_steps + 1).

    After the episode is done every field keeps its last value and `alive[t]` is False.
    `ego_action[t]` is the action applied from step t, decided on the observation of row t
    (the last row repeats the previous one); `ego_collision[t]` / `exo_collision[t]`
    report overlaps during the step that ended at t.
    """

    road: Road
    time_s: jax.Array  # f32[T] s
    x: jax.Array  # f32[T, V] m
    y: jax.Array  # f32[T, V] m
    heading: jax.Array  # f32[T, V] rad
    speed: jax.Array  # f32[T, V] m/s
    accel: jax.Array  # f32[T, V] m/s^2
    length: jax.Array  # f32[V] m
    width: jax.Array  # f32[V] m
    valid: jax.Array  # bool[T, V]
    alive: jax.Array  # bool[T]
    intent: jax.Array  # int32[T, V] Intent codes
    style: jax.Array  # int32[T, V] Style codes
    ego_action: jax.Array  # int32[T] Action codes
    action_executed: jax.Array  # bool[T]
    ego_collision: jax.Array  # bool[T]
    exo_collision: jax.Array  # bool[T]
    outcome: jax.Array  # int32[] Outcome
    travel_time_s: jax.Array  # f32[] s
    info: dict = flax.struct.field(default_factory=dict)
    """The agent's info at each row ([T, ...] arrays; e.g. `intent_probs f32[T, V, 3]` and
    `style_probs f32[T, V, 4]`, the beliefs `cidjax.planning.Agent` decided on at row t);
    empty for agents that report none."""


RECORD_ROWS = (
    "time_s",
    "x",
    "y",
    "heading",
    "speed",
    "accel",
    "valid",
    "alive",
    "intent",
    "style",
    "ego_action",
    "action_executed",
    "ego_collision",
    "exo_collision",
)
"""The per-row fields of an `EpisodeRecord` ([T, ...])."""
