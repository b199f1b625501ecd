"""The highway-env world: road geometry, observations, the ego controller, cidjax's styles
as highway-env vehicles, the evaluation and its bad inputs (short episodes)."""

import json

import jax
import numpy as np
import pytest

pytest.importorskip("highway_env")

from cidjax import road as rd  # noqa: E402
from cidjax.cli import main  # noqa: E402
from cidjax.errors import UserError  # noqa: E402
from cidjax.external.highway_env import road as he_road  # noqa: E402
from cidjax.external.highway_env import vehicles as he_vehicles  # noqa: E402
from cidjax.external.highway_env.adapter import HighwayEnvWorld, get_scenario, make_env  # noqa: E402
from cidjax.external.highway_env.evaluate import (  # noqa: E402
    HighwaySettings,
    evaluate,
    make_ego,
    run_episode,
)
from cidjax.interface import EgoCommand  # noqa: E402
from cidjax.types import Action, Style  # noqa: E402
from cidjax.world.config import default_world_config  # noqa: E402


@pytest.fixture(scope="module")
def world():
    """A highway-v0 world with 6 vehicles, shared by the tests (reset by each)."""
    w = HighwayEnvWorld("highway", "erratic", num_vehicles=5, env_config={"vehicles_count": 6})
    yield w
    w.close()


@pytest.mark.parametrize("name", ["highway", "merge"])
def test_road_geometry_matches_the_env_lanes(name):
    env = make_env(get_scenario(name))
    env.reset(seed=0)
    network = env.unwrapped.road.network
    geometry = he_road.lane_geometry(network)
    road = he_road.make_env_road(geometry, goal_x=370.0, dest_lane=1)
    assert int(road.num_lanes) == 3 and float(road.lane_width) == 4.0
    # Every straight lane beside the road: its centre is the cidjax lane centre.
    lanes = [lane for tos in network.graph.values() for group in tos.values() for lane in group]
    for lane in lanes:
        y = float(lane.start[1])
        if hasattr(lane, "amplitude") or y > geometry.y_right_edge:
            continue  # the merge ramp, beside the road
        cid_y = float(he_road.to_cidjax_y(geometry, y))
        index = he_road.cidjax_lane(geometry, cid_y)
        assert cid_y == pytest.approx(float(rd.lane_center_y(road, index)))
        x = 0.5 * (float(lane.start[0]) + float(lane.end[0]))
        assert bool(rd.lane_exists(road, index, x))
    if name == "merge":
        # The merge lane (cidjax lane 0, the rightmost) exists from 230 m to 310 m only.
        assert list(np.asarray(road.lane_start_x[:3])) == [230.0, 0.0, 0.0]
        assert list(np.asarray(road.lane_end_x[:3])) == [310.0, 460.0, 460.0]
        assert float(road.speed_limit) == 20.0
    else:
        assert float(road.length) == 10000.0 and float(road.speed_limit) == 30.0
    env.close()


def test_observation_of_a_known_set_of_vehicles(world):
    from highway_env.vehicle.behavior import IDMVehicle

    world.reset(0)
    base = world.env.unwrapped
    ego = base.vehicle
    ego.position = np.array([100.0, 4.0])  # highway-env lane 1 = cidjax lane 1 (middle)
    ego.speed = 20.0
    ahead = IDMVehicle(base.road, [130.0, 0.0], heading=0.1, speed=18.0)  # leftmost lane
    beside = IDMVehicle(base.road, [95.0, 8.0], speed=22.0)  # rightmost lane
    far = IDMVehicle(base.road, [900.0, 8.0], speed=22.0)
    base.road.vehicles = [ego, far, ahead, beside]
    world.slots = [ego] + [None] * (world.num_vehicles - 1)
    obs = world.observe()
    valid = np.asarray(obs.valid)
    assert valid.tolist() == [True, True, True, True, False]
    # Nearest first into the free slots: beside (5.7 m), ahead (30.3 m), far.
    np.testing.assert_allclose(np.asarray(obs.x)[:4], [100.0, 95.0, 130.0, 900.0])
    np.testing.assert_allclose(np.asarray(obs.y)[:4], [6.0, 2.0, 10.0, 2.0])
    np.testing.assert_allclose(float(obs.heading[2]), -0.1)
    np.testing.assert_allclose(float(obs.speed[2]), 18.0 * np.cos(0.1), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(obs.length)[:4], 5.0)
    # A vehicle keeps its slot; the slot of one that left stays empty for one observation.
    base.road.vehicles = [ego, ahead, beside]
    obs = world.observe()
    assert np.asarray(obs.valid).tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(np.asarray(obs.x)[:3], [100.0, 95.0, 130.0])


def test_a_left_command_changes_lane_within_the_quintic_duration():
    w = HighwayEnvWorld("highway", "highway-env", env_config={"vehicles_count": 0})
    obs = w.reset(1)
    lane = int(obs.ego_target_lane)
    action = Action.LEFT_LANE_CHANGE if lane < 2 else Action.RIGHT_LANE_CHANGE
    goal = lane + (1 if action == Action.LEFT_LANE_CHANGE else -1)
    steps = int(default_world_config().ego.lc_duration_s / 0.25)  # the 3 s quintic
    report = w.step(EgoCommand.lane(action), obs)
    assert report.executed and w.target_lane == goal
    for _ in range(steps):
        obs = w.observe()
        w.step(EgoCommand.lane(Action.LANE_KEEP), obs)
    obs = w.observe()
    centre = float(rd.lane_center_y(w.road, goal))
    assert abs(float(obs.y[0]) - centre) < 0.25, (float(obs.y[0]), centre)
    assert abs(float(obs.heading[0])) < 0.02
    assert w.ego.lane_index[2] == w.geometry.num_lanes - 1 - goal  # highway-env's lane
    w.close()


def test_styles_are_highway_env_vehicles_with_cidjax_parameters():
    cfg = default_world_config()
    for style, cls in he_vehicles.STYLE_CLASSES.items():
        path = he_vehicles.vehicle_path(style)
        env = make_env(get_scenario("highway"), other_vehicles_type=path, vehicles_count=5)
        env.reset(seed=2)
        others = [v for v in env.unwrapped.road.vehicles if v is not env.unwrapped.vehicle]
        assert others and all(type(v) is cls for v in others)
        v = others[0]
        assert cfg.normal.time_headway[0] <= v.TIME_WANTED <= cfg.normal.time_headway[1]
        assert v.STYLE == Style[{"normal": "NORMAL", "lon_erratic": "LONGITUDINALLY_ERRATIC",
                                  "lat_erratic": "LATERALLY_ERRATIC",
                                  "both_erratic": "BOTH_ERRATIC"}[style]]  # fmt: skip
        for _ in range(8):
            env.step(np.zeros(2, np.float32))
        env.close()
    with pytest.raises(UserError, match="unknown driving style 'wild'; allowed: normal"):
        he_vehicles.vehicle_path("wild")


def test_lane_keeping_episode_is_the_same_for_the_same_seed(world):
    settings = HighwaySettings(planners=("lane-keep",), duration_s=3.0)
    agent = make_ego("lane-keep", settings)
    act = jax.jit(agent.act)
    world.duration_s = 3.0
    first = run_episode(world, "lane-keep", agent, act, seed=4, episode=1)
    again = run_episode(world, "lane-keep", agent, act, seed=4, episode=1)
    other = run_episode(world, "lane-keep", agent, act, seed=4, episode=2)
    drop = ("decision_latency_ms",)
    assert {k: v for k, v in first.items() if k not in drop} == {
        k: v for k, v in again.items() if k not in drop
    }
    assert first["distance_m"] != other["distance_m"]
    assert first["decisions"] == 12 and first["scenario"] == "highway/erratic"


def _agent_episodes_repeat(world, planner: str, **overrides) -> dict:
    settings = HighwaySettings(
        planners=(planner,),
        num_vehicles=world.num_vehicles,
        planner_overrides=((planner, tuple(sorted(overrides.items()))),),
    )
    agent = make_ego(planner, settings)
    act = jax.jit(agent.act)
    world.duration_s = 2.0
    first = run_episode(world, planner, agent, act, seed=0, episode=3)
    again = run_episode(world, planner, agent, act, seed=0, episode=3)
    drop = ("decision_latency_ms",)
    assert {k: v for k, v in first.items() if k not in drop} == {
        k: v for k, v in again.items() if k not in drop
    }
    return first


def test_an_agent_drives_in_highway_env_reproducibly(world):
    # The whole agent (pose history, classifiers, Bayes filter) with a rule planner.
    first = _agent_episodes_repeat(world, "reactive")
    assert first["decisions"] == 8 and first["outcome"] in ("success", "collision")


@pytest.mark.slow
def test_cid_drives_in_highway_env_reproducibly(world):
    # ~80 s of CPU, most of it the planner's compile: outside the default run.
    first = _agent_episodes_repeat(world, "cid", num_scenarios=8, num_trials=2)
    assert first["decisions"] == 8 and first["outcome"] in ("success", "collision")


def test_evaluate_writes_the_tables_and_resumes(tmp_path):
    settings = HighwaySettings(
        scenario="merge", planners=("idm-mobil", "lane-keep"), episodes=2, duration_s=2.0,
        out_dir=str(tmp_path / "run"),
    )  # fmt: skip
    summary = evaluate(settings, show_progress=False)
    assert set(summary["planners"]) == {"idm-mobil", "lane-keep"}
    for name in ("summary.json", "table.md", "table.csv", "tradeoff.png", "episodes.jsonl"):
        assert (tmp_path / "run" / name).is_file()
    table = (tmp_path / "run" / "table.md").read_text()
    assert "Distance covered" in table and "| idm-mobil |" in table
    lines = (tmp_path / "run" / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 4 and all("distance_m" in json.loads(line) for line in lines)
    again = evaluate(settings, show_progress=False)  # everything is done: nothing reruns
    assert (tmp_path / "run" / "episodes.jsonl").read_text().splitlines() == lines
    for name, stats in summary["planners"].items():
        assert again["planners"][name]["distance_mean_m"] == stats["distance_mean_m"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--scenario", "roundabout"],
            "unknown highway-env scenario 'roundabout'; allowed: highway, merge, merge-dense",
        ),  # fmt: skip
        (["--traffic", "wild"], "unknown traffic 'wild'; allowed: erratic, normal"),
        (["--planners", "cid,nope"], "unknown ego(s) nope; allowed:"),
    ],
)
def test_bad_highway_env_input_is_a_clean_error(argv, message, capsys, tmp_path):
    argv = ["evaluate", "--world", "highway-env", "--out", str(tmp_path / "x"), *argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "cidjax evaluate: error:" in err and message in err


def test_bad_vehicle_type_and_scenario_flags_are_user_errors(capsys):
    with pytest.raises(UserError, match="other_vehicles_type 'nowhere.Car' does not exist"):
        make_env(get_scenario("highway"), other_vehicles_type="nowhere.Car")
    assert main(["evaluate", "--scenario", "merge"]) == 2
    assert "--scenario is a setting of --world highway-env" in capsys.readouterr().err


def test_merge_dense_places_its_traffic_apart_and_merge_keeps_merge_v0s():
    dense = make_env(get_scenario("merge-dense"))
    dense.reset(seed=3)
    road = dense.unwrapped.road
    lanes = [v.lane_index for v in road.vehicles if v is not dense.unwrapped.vehicle]
    assert sum(lane[:2] == ("a", "b") for lane in lanes) == 8
    assert sum(lane[:2] == ("j", "k") for lane in lanes) == 3
    for lane in set(lanes):
        s = sorted(float(v.position[0]) for v in road.vehicles if v.lane_index == lane)
        assert all(b - a >= 14.0 - 1e-6 for a, b in zip(s, s[1:], strict=False)), lane
    plain = make_env(get_scenario("merge"))
    plain.reset(seed=3)
    assert len(plain.unwrapped.road.vehicles) == 5  # merge-v0: ego, 3 main, 1 ramp
    with pytest.raises(UserError, match="main_vehicles must be a non-negative integer"):
        make_env(get_scenario("merge"), main_vehicles=-1).reset(seed=0)


def test_crashed_and_stuck_cars_leave_the_road_after_a_while():
    """A crashed other car, and one stopped behind an obstacle, are taken off after
    STUCK_REMOVE_S; a car merely driving stays; the ego is never removed."""
    from highway_env.vehicle.objects import Obstacle

    from cidjax.external.highway_env.adapter import STUCK_REMOVE_S

    w = HighwayEnvWorld("highway", "normal", num_vehicles=5, env_config={"vehicles_count": 3})
    w.reset(seed=0)
    road = w.env.unwrapped.road
    ego, others = w.ego, [v for v in road.vehicles if v is not w.ego]
    wreck = others[0]
    wreck.crashed, wreck.speed = True, 0.0
    lane = road.network.get_lane(others[1].lane_index)
    s, _ = lane.local_coordinates(others[1].position)
    road.objects.append(Obstacle(road, lane.position(s + 60.0, 0.0)))
    queued = type(others[1])(road, lane.position(s + 50.0, 0.0), speed=0.0)
    road.vehicles.append(queued)
    assert he_vehicles.blocked_ahead(road, queued) and not he_vehicles.blocked_ahead(
        road, others[1]
    )
    for _ in range(int(STUCK_REMOVE_S / 0.25) - 1):
        w._clear_stuck()
    assert wreck in road.vehicles and queued in road.vehicles
    w._clear_stuck()
    assert wreck not in road.vehicles and queued not in road.vehicles
    assert ego in road.vehicles and others[1] in road.vehicles and others[2] in road.vehicles
    w.close()
