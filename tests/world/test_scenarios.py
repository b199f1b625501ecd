"""Scenarios as data: registry, determinism, shared shapes, and bad input."""

import dataclasses

import jax
import numpy as np
import pytest
import yaml

from cidjax import road as rd
from cidjax.types import Style
from cidjax.world import env
from cidjax.world import scenarios as sc
from cidjax.world.config import (
    load_world_config,
    world_config_from_dict,
    world_config_to_dict,
)


def test_registry_lists_the_papers_scenarios():
    names = sc.list_scenarios()
    for name in ["scenario-1", "scenario-2", "scenario-3", "scenario-4", "scenario-5"]:
        assert name in names
    assert "adversarial" in names and "normal" in names
    assert all(sc.get_scenario(n).description for n in names)


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(ValueError, match="scenario-1.*scenario-5"):
        sc.get_scenario("scenario-9")
    with pytest.raises(ValueError, match="known scenarios"):
        sc.sample_scenario("nope", 0)


def test_same_seed_same_params_and_shared_shapes(config):
    a = sc.sample_scenario("adversarial", 5, config)
    b = sc.sample_scenario("adversarial", 5, config)
    c = sc.sample_scenario("adversarial", 6, config)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    assert not np.array_equal(a.x, c.x)
    for name in sc.list_scenarios():
        params = sc.sample_scenario(name, 0, config)
        assert params.x.shape == (config.max_vehicles,), name


def test_scenario_contents_match_the_paper(config):
    s1 = sc.sample_scenario("scenario-1", 0, config)
    exo_styles = np.asarray(s1.style)[np.asarray(s1.valid)][1:]
    assert list(exo_styles) == [Style.LATERALLY_ERRATIC]
    assert float(s1.speed[1]) < 0.6 * float(s1.road.speed_limit)  # slow
    s3 = sc.sample_scenario("scenario-3", 0, config)
    assert list(np.asarray(s3.style)[1:3]) == [Style.LONGITUDINALLY_ERRATIC] * 2
    assert len(set(np.asarray(rd.lane_index(s3.road, s3.y[1:3])).tolist())) == 2  # two lanes
    s5 = sc.sample_scenario("scenario-5", 0, config)
    assert list(np.asarray(s5.style_after)[1:3]) == [Style.NORMAL] * 2
    assert np.all(np.isfinite(np.asarray(s5.switch_time_s)[1:3]))
    normal = sc.sample_scenario("normal", 0, config)
    assert int(np.sum(normal.valid)) >= 7
    assert np.all(np.asarray(normal.style) == Style.NORMAL)
    queue = sc.sample_scenario("normal-queue", 0, config)
    lanes = np.asarray(rd.lane_index(queue.road, queue.y))[np.asarray(queue.valid)]
    assert lanes[0] == 1 and list(lanes[1:9]) == [0] * 8  # eight queued cars beside the ego
    assert list(np.asarray(queue.keeps_lane)[:10]) == [False] + [True] * 8 + [False]
    assert np.all(np.asarray(queue.style)[np.asarray(queue.valid)] == Style.NORMAL)


def test_keeps_lane_turns_off_mobil_and_leaves_the_other_draws(config):
    """A `keeps_lane` driver never clears MOBIL's threshold; every other draw is as without
    the flag (so the scenarios without it keep their episodes)."""
    vehicles = [
        {"x": 20.0, "lane": 0},
        {"x": 60.0, "lane": 0, "style": "NORMAL", "keeps_lane": True},
        {"x": 60.0, "lane": 1, "style": "NORMAL"},
    ]
    with_flag = sc.build_scenario_params(ROAD, vehicles, config)
    without = sc.build_scenario_params(
        ROAD, [vehicles[0], {**vehicles[1], "keeps_lane": False}, vehicles[2]], config
    )
    key = jax.random.key(3)
    a = env.sample_driver_params(key, with_flag, config)
    b = env.sample_driver_params(key, without, config)
    assert np.isinf(a.lc_threshold[1]) and np.isfinite(b.lc_threshold[1])
    np.testing.assert_array_equal(np.delete(a.lc_threshold, 1), np.delete(b.lc_threshold, 1))
    np.testing.assert_array_equal(a.desired_speed, b.desired_speed)


def test_adversarial_mixture_covers_all_five(config):
    seen = set()
    for seed in range(60):
        params = sc.sample_scenario("adversarial", seed, config)
        exo = tuple(np.asarray(params.style)[1:][np.asarray(params.valid)[1:]].tolist())
        after = tuple(np.asarray(params.style_after)[1:][np.asarray(params.valid)[1:]].tolist())
        seen.add((exo, after))
    assert len(seen) == 5


ROAD = rd.make_road(2)


@pytest.mark.parametrize(
    ("vehicles", "match"),
    [
        ([{"x": 20.0, "lane": 0, "speed": -1.0}], "ego.speed must be >= 0"),
        (
            [{"x": 20.0, "lane": 0, "speed": 5.0}, {"x": 22.0, "lane": 0, "speed": 5.0}],
            "overlap at the start",
        ),
        ([{"x": 20.0, "lane": 2, "speed": 5.0}], "lane=2 does not exist"),
        ([{"x": 900.0, "lane": 0, "speed": 5.0}], "off the road"),
        (
            [{"x": 20.0, "lane": 0}, {"x": 60.0, "lane": 0, "style": "ANGRY"}],
            "vehicles\\[0\\].style must be one of",
        ),
        ([{"x": 20.0, "lane": 0, "colour": "red"}], "unknown key"),
        ([{"x": 20.0, "lane": 0}, {"x": 60.0, "lane": 1, "desired_speed": 0.0}], "desired_speed"),
        ([{"x": 20.0, "lane": 0}, {"x": 60.0, "lane": 1, "keeps_lane": 1}], "true or false"),
    ],
)
def test_bad_vehicles_name_the_field(config, vehicles, match):
    with pytest.raises(ValueError, match=match):
        sc.build_scenario_params(ROAD, vehicles, config)


def test_too_many_vehicles(config):
    vehicles = [{"x": 10.0 + 10.0 * i, "lane": 0} for i in range(config.max_vehicles + 1)]
    with pytest.raises(ValueError, match="max_vehicles"):
        sc.build_scenario_params(rd.make_road(1, length=700.0), vehicles, config)


def _write(tmp_path, spec):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


BASE = {
    "name": "t",
    "description": "test",
    "road": {"num_lanes": 2},
    "ego": {"x": 20.0, "lane": 0},
    "vehicles": [{"style": "NORMAL", "lane": 1, "x": 60.0}],
}


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"colour": 1}, "unknown key.*colour"),
        ({"road": {"num_lanes": 2, "lanes": 3}}, "unknown key.*lanes"),
        ({"ego": {"lane": 0}}, "missing key.*'x'"),
        ({"kind": "zoo"}, "kind must be one of"),
        ({"vehicles": [{"style": "NORMAL", "lane": 1, "x": {"uniform": [5]}}]}, "uniform"),
        (
            {"vehicles": [{"style": "NORMAL", "lane": 1, "x": 60.0, "keeps_lane": "yes"}]},
            "keeps_lane must be true or false",
        ),
    ],
)
def test_bad_scenario_files(tmp_path, patch, match):
    with pytest.raises(ValueError, match=match):
        sc.load_scenario_file(_write(tmp_path, {**BASE, **patch}))


@pytest.mark.parametrize(
    ("road", "match"),
    [({"num_lanes": 0}, "num_lanes"), ({"num_lanes": 2, "dest_lane": 3}, "dest_lane")],
)
def test_impossible_roads_in_files(tmp_path, config, road, match, monkeypatch):
    scenario = sc.load_scenario_file(_write(tmp_path, {**BASE, "road": road}))
    monkeypatch.setattr(sc, "_registry", lambda: {"t": scenario})
    with pytest.raises(ValueError, match=match):
        sc.sample_scenario("t", 0, config)


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        sc.load_scenario_file("/nonexistent/scenario.yaml")


def test_world_config_round_trip_and_errors(config, tmp_path):
    data = world_config_to_dict(config)
    assert world_config_from_dict(data) == config
    with pytest.raises(ValueError, match="unknown key.*'wheels'"):
        world_config_from_dict({**data, "wheels": 4})
    bad = {**data, "normal": {**data["normal"], "politness": [0, 1]}}
    with pytest.raises(ValueError, match="politness"):
        world_config_from_dict(bad)
    missing = {k: v for k, v in data.items() if k != "ego"}
    with pytest.raises(ValueError, match="missing key.*ego"):
        world_config_from_dict(missing)
    with pytest.raises(ValueError, match="time_headway"):
        world_config_from_dict({**data, "normal": {**data["normal"], "time_headway": [2, 1]}})
    with pytest.raises(ValueError, match="substeps"):
        dataclasses.replace(config, substeps=0)
    with pytest.raises(FileNotFoundError):
        load_world_config(tmp_path / "none.yaml")
