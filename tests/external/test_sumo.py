"""The SUMO world: the network of a road, SUMO's normal drivers, the ego controller, both
collision checks, bad input, and the commands (short episodes, lane-keeping ego)."""

import json
import sys

import numpy as np
import pytest

pytest.importorskip("libsumo")
pytest.importorskip("sumo")

from cidjax import road as rd  # noqa: E402
from cidjax.cli import main  # noqa: E402
from cidjax.errors import UserError  # noqa: E402
from cidjax.external.sumo import network, runtime, styles  # noqa: E402
from cidjax.external.sumo.world import EGO_ID, SumoWorld, vehicle_id  # noqa: E402
from cidjax.interface import EgoCommand, SpeedMode  # noqa: E402
from cidjax.types import Action, Style  # noqa: E402
from cidjax.world import scenarios  # noqa: E402
from cidjax.world.config import default_world_config  # noqa: E402

CONFIG = default_world_config()


@pytest.fixture(scope="module")
def world():
    """One SUMO world shared by the tests (libsumo holds one simulation per process)."""
    w = SumoWorld(CONFIG)
    yield w
    w.close()


def _params(road, vehicles):
    return scenarios.build_scenario_params(road, vehicles, CONFIG, name="test")


@pytest.mark.parametrize("road_index", [0, 2, 3])
def test_network_has_the_lanes_and_goal_of_the_config(tmp_path, road_index):
    spec = scenarios.get_scenario("normal").spec["roads"][road_index]
    spec = {k: (v if not isinstance(v, dict) else v["choice"][-1]) for k, v in spec.items()}
    road = rd.make_road(**spec)
    net = network.build_network(road, tmp_path)
    lanes = network.read_lanes(net.path)
    width = float(road.lane_width)
    starts = np.asarray(road.lane_start_x)
    ends = np.asarray(road.lane_end_x)
    for stretch in net.stretches:
        shapes = lanes[stretch.edge]
        assert len(shapes) == stretch.num_lanes
        for j, (x0, y0, x1, y1) in enumerate(shapes):
            lane = stretch.lo + j
            assert y0 == pytest.approx((lane + 0.5) * width) and y1 == pytest.approx(y0)
            assert (x0, x1) == pytest.approx((stretch.start_x, stretch.end_x))
            assert starts[lane] <= x0 and x1 <= ends[lane]  # the lane exists there
    # Every lane of the config is in the network over exactly its extent.
    for lane in range(int(road.num_lanes)):
        covered = [s for s in net.stretches if s.has_lane(lane)]
        assert covered[0].start_x == pytest.approx(starts[lane])
        assert covered[-1].end_x == pytest.approx(ends[lane])
    # The goal: the destination lane exists in SUMO's edge at goal_x.
    goal = net.stretches[net.stretch_at(float(road.goal_x))]
    assert goal.has_lane(int(road.dest_lane))


def test_a_road_sumo_cannot_build_names_the_field(tmp_path):
    road = rd.make_road(3, lane_start_x=[0.0, 300.0, 0.0], lane_end_x=[700.0, 700.0, 700.0])
    with pytest.raises(UserError, match=r"road\.lane_start_x"):
        network.build_network(road, tmp_path)


def test_missing_extra_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "libsumo", None)
    with pytest.raises(UserError, match=r"pip install 'cidjax\[sumo\]'"):
        runtime.import_libsumo()


def test_normal_drivers_stay_collision_free_for_60_s(world):
    params = scenarios.sample_scenario("normal", 3, CONFIG)
    obs = world.reset(params, 3)
    assert int(np.asarray(obs.valid).sum()) >= 7
    # A slow lane-keeping ego (6 m/s: the goal is out of reach for 60 s), SUMO's drivers
    # around and behind it.
    slow = EgoCommand(
        action=np.int32(Action.LANE_KEEP),
        speed_mode=np.int32(SpeedMode.TARGET_SPEED),
        speed_value=np.float32(6.0),
    )
    for _ in range(240):  # 60 s
        report = world.step(slow)
        assert not report.exo_collision
        assert not world.done
    assert world.time_s == pytest.approx(60.0)
    assert world.sumo_collisions == [] and world.box_collisions == []
    record = world.record()
    for j in np.nonzero(record.valid[0, 1:])[0] + 1:  # SUMO drove each of them on
        last = int(np.nonzero(record.valid[:, j])[0][-1])
        assert record.x[last, j] - record.x[0, j] > 10.0


def test_ego_follows_left_into_the_next_lane_within_the_quintic(world):
    road = rd.make_road(2, length=700.0, goal_x=650.0, dest_lane=1)
    params = _params(road, [{"x": 50.0, "lane": 0, "speed": 10.0}])
    obs = world.reset(params, 0)
    report = world.step(EgoCommand.lane(Action.LEFT_LANE_CHANGE), obs)
    assert report.executed and world.target_lane == 1
    for _ in range(int(CONFIG.ego.lc_duration_s / 0.25) - 1):
        world.step(EgoCommand.lane(Action.LANE_KEEP))
    centre = float(rd.lane_center_y(road, 1))
    assert world.ego_y == pytest.approx(centre, abs=0.02)
    # SUMO has the ego where cidjax's controller put it (front bumper = centre + L/2).
    fx, fy = world.traci.vehicle.getPosition(EGO_ID)
    assert fy == pytest.approx(centre, abs=0.02)
    assert fx == pytest.approx(world.ego_x + 0.5 * world.length[0], abs=0.02)
    assert world.traci.vehicle.getLaneIndex(EGO_ID) == 1


def test_a_staged_collision_is_caught_by_both_checks(world):
    road = rd.make_road(2, length=700.0, goal_x=650.0)
    stopped = {"x": 70.0, "lane": 0, "speed": 0.0, "style": "NORMAL", "desired_speed": 0.1}
    params = _params(road, [{"x": 50.0, "lane": 0, "speed": 12.0}, stopped])
    world.reset(params, 0)
    rush = EgoCommand(
        action=np.int32(Action.LANE_KEEP),
        speed_mode=np.int32(SpeedMode.TARGET_SPEED),
        speed_value=np.float32(13.0),
    )
    report = None
    for _ in range(20):
        report = world.step(rush)
        if world.done:
            break
    assert report is not None and report.sumo_collision and report.box_collision
    assert world.record().outcome == 2  # COLLISION


def test_erratic_styles_move_as_their_style(world):
    params = scenarios.sample_scenario("scenario-4", 0, CONFIG)
    world.reset(params, 0)
    for _ in range(80):  # 20 s
        world.step(EgoCommand.lane(Action.LANE_KEEP))
        if world.done:
            break
    record = world.record()
    style = record.style[0]
    lon = int(np.nonzero(style == Style.LONGITUDINALLY_ERRATIC)[0][0])
    lat = int(np.nonzero(style == Style.LATERALLY_ERRATIC)[0][0])
    accel = np.diff(record.speed[:, lon]) / 0.25
    assert accel.min() < -2.0 and accel.max() > 1.0  # hard brakes and boosts
    centre = (np.floor(record.y[:, lat] / 3.0) + 0.5) * 3.0
    assert np.abs(record.y[:, lat] - centre).max() > 0.3  # wanders off the lane centre


def test_evaluate_and_simulate_commands(tmp_path):
    out = tmp_path / "run"
    args = [
        "evaluate", "--world", "sumo", "--suite", "scenario-2", "--episodes", "1",
        "--planners", "lane-keep", "--out", str(out), "--quiet",
    ]  # fmt: skip
    assert main(args) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["planner"] == "lane-keep"
    for name in ("summary.json", "table.md", "table.csv", "run.json"):
        assert (out / name).is_file()
    assert main(args) == 0  # resumes: nothing to run
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1
    gif = tmp_path / "sumo.gif"
    code = main(["simulate", "--world", "sumo", "--steps", "12", "--render", str(gif)])
    assert code == 0 and gif.stat().st_size > 0


def test_same_seed_same_episode(world):
    params = scenarios.sample_scenario("scenario-5", 4, CONFIG)
    runs = []
    for _ in range(2):
        world.reset(params, 4)
        for _ in range(40):
            world.step(EgoCommand.lane(Action.LANE_KEEP))
            if world.done:
                break
        runs.append(world.record())
    assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].y, runs[1].y)


def test_bad_settings_are_refused():
    with pytest.raises(UserError, match="car_following"):
        SumoWorld(CONFIG, car_following="Wiedemann")
    with pytest.raises(UserError, match="step_length_s"):
        SumoWorld(CONFIG, step_length_s=0.07)


def test_sumo_vehicles_have_the_scenario_sizes(world):
    road = rd.make_road(2, length=700.0, goal_x=650.0)
    params = _params(road, [{"x": 50.0, "lane": 0, "speed": 12.0}, {"x": 80.0, "lane": 1}])
    world.reset(params, 0)
    tc = world.traci.vehicle
    for slot in (0, 1):
        vid = EGO_ID if slot == 0 else vehicle_id(slot)
        assert tc.getLength(vid) == pytest.approx(world.length[slot], abs=1e-6)
        assert tc.getWidth(vid) == pytest.approx(world.width[slot], abs=1e-6)
    assert world.length[0] != 5.0  # SUMO's default, which an unset size would show


def test_keeps_lane_turns_off_sumo_lane_changes_for_normal_drivers_only(world):
    road = rd.make_road(2, length=700.0, goal_x=650.0)
    ego = {"x": 50.0, "lane": 0, "speed": 12.0}
    queued = {"x": 80.0, "lane": 1, "style": "NORMAL", "keeps_lane": True}
    free = {"x": 120.0, "lane": 1, "style": "NORMAL"}
    world.reset(_params(road, [ego, queued, free]), 0)
    tc = world.traci.vehicle
    assert tc.getLaneChangeMode(vehicle_id(1)) == styles.KEEPS_LANE_LC_MODE
    assert tc.getLaneChangeMode(vehicle_id(2)) == styles.NORMAL_LC_MODE
    erratic = {**queued, "style": "LATERALLY_ERRATIC"}
    with pytest.raises(UserError, match=r"vehicles\[0\]: keeps_lane .* NORMAL throughout"):
        world.reset(_params(road, [ego, erratic]), 0)
