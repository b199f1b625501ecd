"""The four driving styles are distinguishable in generated data, as their definitions say."""

import jax
import numpy as np
import pytest

import cidjax.world as world
from cidjax import road as rd
from cidjax.types import Style
from cidjax.world import scenarios as sc

BATCH = 64  # = conftest.BATCH (the jitted batch size)


@pytest.fixture(scope="module")
def style_episodes(config, run_batch):
    # Three lanes, one vehicle per style spread far apart (little interaction), ego behind.
    road = rd.make_road(3, length=1500.0, goal_x=1450.0, dest_lane=1)
    suites = []
    rng = np.random.default_rng(0)
    for _ in range(BATCH):
        vehicles = [{"x": 5.0, "lane": 1, "speed": 0.0}]
        for k, style in enumerate(Style):
            vehicles.append(
                {
                    "x": 120.0 + 90.0 * k + rng.uniform(-10, 10),
                    "lane": 1,
                    "speed": 8.0,
                    "desired_speed": 8.0,
                    "style": style.name,
                }
            )
        suites.append(sc.build_scenario_params(road, vehicles, config))
    suite = jax.tree.map(lambda *a: np.stack(a), *suites)
    rec = run_batch(sc.episode_keys(range(BATCH)), suite)
    return rec


def _window_variances(a):
    """Variance within 1 s windows (4 steps, as the classifiers see them): [B * W, 4]."""
    a = np.asarray(a)[:, 1:, 1:5]  # [B, T, 4 styles]; vehicle k + 1 has style k
    windows = a[:, : a.shape[1] // 4 * 4].reshape(a.shape[0], -1, 4, 4)  # [B, W, 4 t, 4 v]
    return windows.var(axis=2).reshape(-1, 4)


def _per_vehicle_variances(rec):
    return _window_variances(rec.y), np.asarray(rec.accel)[:, 1:, 1:5].var(axis=1)


def test_lateral_variance_separates_laterally_erratic(style_episodes):
    # Lateral position variance within 1 s windows: normal and longitudinally erratic
    # drivers keep their lane most of the time (a rare smooth change), laterally erratic
    # ones oscillate and swerve.
    var_y, _ = _per_vehicle_variances(style_episodes)
    med = np.median(var_y, axis=0)  # NORMAL, LON, LAT, BOTH
    calm = max(med[Style.NORMAL], med[Style.LONGITUDINALLY_ERRATIC])
    assert med[Style.LATERALLY_ERRATIC] > 10 * calm + 0.005, med
    assert med[Style.BOTH_ERRATIC] > 10 * calm + 0.005, med


def test_accel_variance_separates_longitudinally_erratic(style_episodes):
    # Longitudinal acceleration variance over the episode: IDM is smooth, erratic
    # drivers brake and accelerate hard.
    _, var_a = _per_vehicle_variances(style_episodes)
    med = np.median(var_a, axis=0)
    calm = max(med[Style.NORMAL], med[Style.LATERALLY_ERRATIC])
    assert med[Style.LONGITUDINALLY_ERRATIC] > 5 * calm, med
    assert med[Style.BOTH_ERRATIC] > 5 * calm, med


def test_normal_drivers_do_not_collide_with_each_other(config, run_batch):
    seeds = list(range(BATCH))
    rec = run_batch(sc.episode_keys(seeds), sc.sample_suite("normal", seeds, config))
    assert not bool(np.asarray(rec.exo_collision).any())


@pytest.mark.slow
def test_200_full_normal_episodes_without_exo_collisions(config):
    seeds = list(range(200))
    rec = world.rollout_batch(
        sc.episode_keys(seeds), sc.sample_suite("normal", seeds, config), config
    )
    assert rec.x.shape[1] == config.max_steps + 1
    assert not bool(np.asarray(rec.exo_collision).any())
