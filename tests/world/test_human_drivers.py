"""Human-like normal drivers (configs/world/human.yaml, cidjax/world/drivers/human.py)."""

import dataclasses

import jax
import numpy as np
import pytest

import cidjax.world as world
from cidjax import road as rd
from cidjax.errors import UserError
from cidjax.types import Intent, Style
from cidjax.world import scenarios as sc
from cidjax.world.config import (
    CONFIG_DIR,
    load_world_config,
    world_config_from_dict,
    world_config_to_dict,
)
from cidjax.world.drivers import human

BATCH = 8
STEPS = 160  # 40 s


@pytest.fixture(scope="module")
def human_config():
    return load_world_config(CONFIG_DIR / "human.yaml")


def _lane_keepers(config, lanes: int = 2):
    """Episodes of 4 normal drivers spread out in lane 0 (ego far behind, stopped)."""
    road = rd.make_road(lanes, length=1500.0, goal_x=1450.0, dest_lane=0)
    rng = np.random.default_rng(1)
    params = []
    for _ in range(BATCH):
        vehicles = [{"x": 5.0, "lane": lanes - 1, "speed": 0.0}]
        for k in range(4):
            x = 100.0 + 120.0 * k + rng.uniform(-10, 10)
            vehicles.append({"x": x, "lane": 0, "speed": 10.0, "desired_speed": 10.0})
        params.append(sc.build_scenario_params(road, vehicles, config))
    return jax.tree.map(lambda *a: np.stack(a), *params)


@pytest.fixture(scope="module")
def human_keepers(human_config):
    """One lane: nobody can change lanes, so every row is lane keeping."""
    scen = _lane_keepers(human_config, lanes=1)
    return world.rollout_batch(sc.episode_keys(range(BATCH)), scen, human_config, num_steps=STEPS)


@pytest.fixture(scope="module")
def human_traffic(human_config):
    seeds = list(range(BATCH))
    return world.rollout_batch(
        sc.episode_keys(seeds),
        sc.sample_suite("normal", seeds, human_config),
        human_config,
        num_steps=STEPS,
    )


def test_human_config_loads_and_turns_the_variability_on(human_config):
    assert human_config.normal.human
    assert not world.default_world_config().normal.human
    data = world_config_to_dict(human_config)
    del data["normal"]["wander_tau"]
    with pytest.raises(UserError, match=r"missing key\(s\) \['wander_tau'\] in world.normal"):
        world_config_from_dict(data)
    data["normal"]["wander_tau"] = 6.0
    data["normal"]["wander"] = 1.0
    with pytest.raises(UserError, match=r"unknown key\(s\) \['wander'\] in world.normal"):
        world_config_from_dict(data)


def test_lane_keepers_sit_off_centre_wander_and_revert(human_keepers):
    y = np.asarray(human_keepers.y)[:, :, 1:5]  # [B, T, 4], all in lane 0 (centre 1.5 m)
    offset = y - 1.5
    assert np.all(np.asarray(human_keepers.intent)[:, :, 1:5] == Intent.LANE_KEEP)
    # Nonzero and bounded: a typical offset of tenths of a metre, never past the cap.
    assert 0.1 < np.median(np.abs(offset)) < 0.6
    assert np.abs(offset).max() <= 1.0 + 0.05
    # Wander: each vehicle's offset moves over the episode (not a fixed bias only).
    assert np.median(offset[:, 40:].std(axis=1)) > 0.03
    # Mean-reverting: the offset's autocorrelation decays with the lag (unlike a random
    # walk's, it falls well below 1 within the 40 s).
    late = offset[:, 40:] - offset[:, 40:].mean(axis=1, keepdims=True)
    flat = late.transpose(0, 2, 1).reshape(-1, late.shape[1])

    def autocorr(lag):
        a, b = flat[:, :-lag], flat[:, lag:]
        return np.mean(
            np.sum(a * b, axis=1) / np.sqrt(np.sum(a * a, axis=1) * np.sum(b * b, axis=1))
        )

    assert autocorr(4) > autocorr(60)
    assert autocorr(60) < 0.6


def _roughness(speed):
    """Median |second difference| of the speed over 0.25 s steps (m/s): 0 for a smooth
    IDM, the acceleration noise's kicks otherwise."""
    return float(np.median(np.abs(np.diff(np.asarray(speed), 2, axis=1))))


def test_lane_keepers_have_speed_noise(human_keepers):
    speed = np.asarray(human_keepers.speed)[:, 40:, 1:5]
    assert _roughness(speed) > 0.005
    assert np.median(speed.std(axis=1)) > 0.05
    assert np.all(np.abs(speed - 10.0) < 5.0)  # noise around the desired 10 m/s, bounded


def test_default_config_has_no_wander_nor_noise():
    config = world.default_world_config()
    scen = _lane_keepers(config, lanes=1)
    rec = world.rollout_batch(sc.episode_keys(range(BATCH)), scen, config, num_steps=STEPS)
    np.testing.assert_array_equal(np.asarray(rec.y)[:, :, 1:5], 1.5)
    assert _roughness(np.asarray(rec.speed)[:, 40:, 1:5]) < 5e-4


def test_lane_change_durations_lie_in_the_configured_range(human_config, human_traffic):
    intent = np.asarray(human_traffic.intent)
    valid = np.asarray(human_traffic.valid)
    durations = []
    for b in range(BATCH):
        for v in range(1, intent.shape[2]):
            run = 0
            for t in range(intent.shape[1]):
                if intent[b, t, v] != Intent.LANE_KEEP and valid[b, t, v]:
                    run += 1
                    continue
                if run and t - run > 0 and valid[b, t, v]:
                    durations.append(run * human_config.step_s)
                run = 0
    assert len(durations) >= 5, durations
    lo, hi = human_config.normal.lc_duration
    pause = human_config.normal.hesitation_s[1]
    step = human_config.step_s
    assert min(durations) >= lo - step, durations
    assert max(durations) <= hi + pause + step, durations


def test_human_traffic_stays_on_the_road_without_nan(human_traffic):
    rec = human_traffic
    for leaf in (rec.x, rec.y, rec.speed, rec.accel, rec.heading):
        assert np.all(np.isfinite(np.asarray(leaf)))
    valid = np.asarray(rec.valid)
    top = (np.asarray(rec.road.num_lanes) * np.asarray(rec.road.lane_width))[:, None, None]
    half = 0.5 * np.asarray(rec.width)[:, None, :]
    y = np.asarray(rec.y)
    assert not np.any(valid & ((y < -half) | (y > top + half)))
    assert not np.asarray(rec.exo_collision).any()
    assert np.all(np.asarray(rec.style) == Style.NORMAL)


def test_offset_bounds_keep_clear_of_a_neighbour_and_only_shrink(human_config):
    cfg = human_config.normal
    x = np.array([0.0, 1.0, 300.0], np.float32)
    y = np.array([1.5, 4.5, 4.5], np.float32)
    length = np.full(3, 4.5, np.float32)
    width = np.full(3, 1.8, np.float32)
    valid = np.ones(3, bool)
    lo, hi = human.offset_bounds(x, y, length, width, valid, y, 6.0, cfg)
    lo, hi = np.asarray(lo), np.asarray(hi)
    assert np.all(lo <= 0.0) and np.all(hi >= 0.0)
    # Vehicle 0 may move left only until shy_clearance from vehicle 1 beside it.
    assert hi[0] == pytest.approx(4.5 - 1.8 - cfg.shy_clearance - 1.5, abs=1e-5)
    # Vehicle 2 has nobody beside: the cap or the road edge bound it.
    assert hi[2] == pytest.approx(min(cfg.max_lane_offset, 6.0 - 0.9 + human.EDGE_OVERHANG - 4.5))


def test_hesitation_pauses_only_some_changes(human_config):
    cfg = dataclasses.replace(human_config.normal, hesitation_prob=0.5)
    start = np.ones(4000, bool)
    at, left = human.hesitation_plan(jax.random.PRNGKey(0), start, np.full(4000, 4.0), cfg)
    paused = np.isfinite(np.asarray(at))
    assert 0.4 < paused.mean() < 0.6
    lo, hi = cfg.hesitation_s
    assert np.all((np.asarray(left)[paused] >= lo) & (np.asarray(left)[paused] <= hi))
    assert np.all(np.asarray(left)[~paused] == 0.0)


def test_a_world_file_from_before_the_human_keys_loads_with_them_off():
    """cidjax 0.4 evaluation folders hold a world.yaml without the human keys."""
    from cidjax.world.config import HUMAN_OFF

    data = world_config_to_dict(world.default_world_config())
    for name in HUMAN_OFF:
        del data["normal"][name]
    assert world_config_from_dict(data) == world.default_world_config()
    del data["normal"]["path_margin"]
    with pytest.raises(UserError, match=r"missing key\(s\) \['path_margin'\] in world.normal"):
        world_config_from_dict(data)
