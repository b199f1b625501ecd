"""Property tests (hypothesis) of the world: record invariants and the config round trip.

One compiled program serves every example: `rollout_batch` over a fixed batch of
`BATCH` episodes and `STEPS` steps with the lane-keeping agent; hypothesis varies the
suite, the seeds and (for the hand-made scenes) the values of the `ScenarioParams`, never
a shape or a static argument.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cidjax.world as world
from cidjax import road as rd
from cidjax.types import Style
from cidjax.world import scenarios
from cidjax.world.config import (
    EgoConfig,
    LatErraticConfig,
    LonErraticConfig,
    NormalConfig,
    WorldConfig,
    default_world_config,
    load_world_config,
    save_world_config,
)
from cidjax.world.types import Outcome

BATCH = 4
STEPS = 20  # 5 s
SUITES = ("adversarial", "normal", "scenario-1", "scenario-2", "scenario-3", "scenario-4")
SUITES += ("scenario-5",)
FEW = settings(max_examples=12, deadline=None, database=None)


@pytest.fixture(scope="module")
def config():
    return default_world_config()


@pytest.fixture(scope="module")
def run(config):
    """(seeds [BATCH], scenarios [BATCH]) -> host EpisodeRecord (numpy leaves)."""

    def go(keys, params):
        record = world.rollout_batch(keys, params, config, num_steps=STEPS)
        return jax.tree.map(np.asarray, record)

    return go


def _episode(record, b: int):
    return jax.tree.map(lambda a: a[b], record)


def check_record(rec, config) -> None:
    """Every invariant of one (unbatched, host) `EpisodeRecord`."""
    road = rec.road
    t_rows = rec.time_s.shape[0]
    assert t_rows == STEPS + 1

    # No NaN / inf in any float field (the road's absent-lane slots included).
    for path, leaf in jax.tree_util.tree_leaves_with_path(rec):
        if np.issubdtype(np.asarray(leaf).dtype, np.floating):
            assert np.all(np.isfinite(leaf)), f"non-finite values in {jax.tree_util.keystr(path)}"

    # Time: row t is t steps after the reset, held after the end.
    alive = rec.alive
    assert alive[0]
    # `alive` is monotone: True up to the last step that ran, then False for good.
    assert not np.any(~alive[:-1] & alive[1:]), f"alive resumes: {alive}"
    end = int(alive.sum()) - 1  # the terminal row of a finished episode
    expected_t = np.minimum(np.arange(t_rows), max(end, 0)) * config.step_s
    if int(rec.outcome) == Outcome.RUNNING:
        expected_t = np.arange(t_rows) * config.step_s
    np.testing.assert_allclose(rec.time_s, expected_t, atol=1e-4)

    # The valid mask: the ego is always present, no vehicle appears (none are spawned) and
    # a vehicle that left never comes back.
    valid = rec.valid
    assert np.all(valid[:, 0])
    assert not np.any(~valid[:-1] & valid[1:]), "an invalid slot became valid again"

    # Valid vehicles stay on the road laterally (centre within the lanes' span, with half a
    # body width of slack).
    top = float(road.num_lanes) * float(road.lane_width)
    half = 0.5 * rec.width[None, :]
    y = rec.y
    off = valid & ((y < -half) | (y > top + half))
    assert not off.any(), f"off the road: y={y[off]}, rows/slots {np.argwhere(off)}"

    # Outcome consistent with the rows.
    outcome = int(rec.outcome)
    # No TIMEOUT: STEPS * step_s is far below the time limit.
    assert outcome in (
        Outcome.RUNNING,
        Outcome.SUCCESS,
        Outcome.COLLISION,
        Outcome.MISSED_DESTINATION,
    )
    ego_x, ego_y = rec.x[:, 0], rec.y[:, 0]
    goal = float(road.goal_x)
    collided = bool(rec.ego_collision.any())
    assert (outcome == Outcome.COLLISION) == collided
    if outcome == Outcome.RUNNING:
        assert alive.all()
        assert np.all(ego_x[1:] < goal)
        assert float(rec.travel_time_s) == 0.0
        return
    # A finished episode: the end row is the last alive one (the episode may have ended on
    # the very last step, so `alive[-1]` alone does not tell RUNNING apart).
    assert end >= 1
    assert float(rec.travel_time_s) == pytest.approx(float(rec.time_s[end]), abs=1e-5)
    assert float(rec.travel_time_s) == pytest.approx(end * config.step_s, abs=1e-4)
    # It had not ended before: no collision and the goal not reached on earlier rows.
    assert not rec.ego_collision[:end].any()
    assert np.all(ego_x[1:end] < goal)
    # Frozen after the end.
    for name in ("x", "y", "speed", "valid", "time_s"):
        rows = getattr(rec, name)
        assert np.array_equal(rows[end:], np.broadcast_to(rows[end], rows[end:].shape)), name
    lane = int(np.asarray(rd.lane_index(road, ego_y[end])))
    reached = ego_x[end] >= goal
    if outcome == Outcome.SUCCESS:
        assert reached and lane == int(road.dest_lane)
    elif outcome == Outcome.MISSED_DESTINATION:
        assert reached and lane != int(road.dest_lane)
    elif outcome == Outcome.COLLISION:
        assert rec.ego_collision[end]


seeds_st = st.lists(st.integers(0, 2**31 - 1), min_size=BATCH, max_size=BATCH, unique=True)


@FEW
@given(suite=st.sampled_from(SUITES), seeds=seeds_st)
def test_suite_records_hold_the_invariants(run, config, suite, seeds):
    params = scenarios.sample_suite(suite, seeds, config)
    record = run(scenarios.episode_keys(seeds), params)
    for b in range(BATCH):
        check_record(_episode(record, b), config)


# Hand-made scenes near the goal and close behind other cars, so that SUCCESS,
# MISSED_DESTINATION and COLLISION all happen within STEPS steps.
vehicle_st = st.fixed_dictionaries(
    {
        "dx": st.floats(-40.0, 40.0),
        "lane": st.integers(0, 2),
        "speed": st.floats(0.0, 14.0),
        "style": st.sampled_from([s.name for s in Style]),
        "y_offset": st.floats(-0.6, 0.6),
    }
)
scene_st = st.fixed_dictionaries(
    {
        "num_lanes": st.integers(1, 3),
        "dest_lane": st.integers(0, 2),
        "ego_x": st.floats(560.0, 645.0),
        "ego_lane": st.integers(0, 2),
        "ego_speed": st.floats(0.0, 13.0),
        # A car just ahead in the ego's lane (bumper gap m, speed m/s), or none.
        "lead": st.none() | st.tuples(st.floats(0.1, 12.0), st.floats(0.0, 6.0)),
        "others": st.lists(vehicle_st, min_size=0, max_size=5),
        "seed": st.integers(0, 2**31 - 1),
    }
)


def _build_scene(spec, config):
    """`ScenarioParams` of a drawn scene; vehicles that would overlap one already placed
    are left out (a scenario must not start in a collision)."""
    n = spec["num_lanes"]
    road = rd.make_road(n, length=700.0, goal_x=650.0, dest_lane=min(spec["dest_lane"], n - 1))
    ego_lane = min(spec["ego_lane"], n - 1)
    vehicles = [{"x": spec["ego_x"], "lane": ego_lane, "speed": spec["ego_speed"]}]
    if spec["lead"] is not None:
        gap, speed = spec["lead"]
        vehicles.append({"x": spec["ego_x"] + 4.5 + gap, "lane": ego_lane, "speed": speed})
    for v in spec["others"]:
        x, lane = spec["ego_x"] + v["dx"], min(v["lane"], n - 1)
        if any(abs(x - u["x"]) < 5.0 and lane == u["lane"] for u in vehicles):
            continue
        vehicles.append(
            {
                "x": x,
                "lane": lane,
                "speed": v["speed"],
                "style": v["style"],
                "y_offset": v["y_offset"],
            }
        )
    return scenarios.build_scenario_params(road, vehicles, config)


@FEW
@given(scenes=st.lists(scene_st, min_size=BATCH, max_size=BATCH))
def test_hand_made_scene_records_hold_the_invariants(run, config, scenes):
    params = [_build_scene(s, config) for s in scenes]
    stacked = jax.tree.map(lambda *leaves: np.stack(leaves), *params)
    keys = scenarios.episode_keys([s["seed"] for s in scenes])
    record = run(keys, stacked)
    for b in range(BATCH):
        check_record(_episode(record, b), config)


# ---------------------------------------------------------------- config round trip

positive = st.floats(1e-3, 1e3, allow_nan=False, allow_infinity=False)
non_negative = st.floats(0.0, 1e3, allow_nan=False, allow_infinity=False)
ranges = st.tuples(non_negative, non_negative).map(lambda r: (min(r), max(r)))


def _section(cls, floats):
    strategies = {}
    for field in dataclasses.fields(cls):
        strategies[field.name] = ranges if field.type == "Range" else floats
    return st.builds(cls, **strategies)


world_config_st = st.builds(
    WorldConfig,
    max_vehicles=st.integers(1, 64),
    step_s=positive,
    substeps=st.integers(1, 20),
    time_limit_s=positive,
    exit_margin=non_negative,
    ego=_section(EgoConfig, positive),
    normal=_section(NormalConfig, non_negative),
    lon_erratic=_section(LonErraticConfig, non_negative),
    lat_erratic=_section(LatErraticConfig, non_negative),
)


@settings(max_examples=25, deadline=None, database=None)
@given(cfg=world_config_st)
def test_world_config_save_load_round_trip(tmp_path_factory, cfg):
    path = tmp_path_factory.mktemp("cfg") / "world.yaml"
    save_world_config(cfg, path)
    loaded = load_world_config(path)
    assert loaded == cfg
    assert hash(loaded) == hash(cfg)
    for field in dataclasses.fields(WorldConfig):
        assert type(getattr(loaded, field.name)) is type(getattr(cfg, field.name))
