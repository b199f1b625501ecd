"""The closed-loop evaluation: reproducibility, resume, sharding, bad input (tiny settings)."""

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import pytest

from cidjax.evaluation.runner import EvalSettings, evaluate
from cidjax.world.config import default_world_config, load_world_config, save_world_config

# Short episodes (they end by timeout) and the cheap planners keep this fast on 2 cores.
TINY_WORLD = dataclasses.replace(default_world_config(), time_limit_s=6.0)
CHEAP = ("reactive", "simmobility")


def _settings(out_dir, **kw):
    base = dict(
        suite="adversarial",
        planners=CHEAP,
        episodes=3,
        seed=7,
        out_dir=str(out_dir),
        batch_size=2,
        chunk_steps=8,
        gifs=False,
    )
    base.update(kw)
    return EvalSettings(**base)


def _table(out_dir):
    summary = json.loads((out_dir / "summary.json").read_text())
    return summary["planners"], (out_dir / "table.csv").read_text()


def _without_latency(planners):
    return {
        p: {k: v for k, v in s.items() if k not in ("decision_latency_ms", "compile_s", "run_s")}
        for p, s in planners.items()
    }


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    evaluate(_settings(out), world_config=TINY_WORLD, show_progress=False)
    return out


def test_summary_has_every_key(full_run):
    planners, _ = _table(full_run)
    assert sorted(planners) == sorted(CHEAP)
    for stats in planners.values():
        assert stats["episodes"] == 3
        for key in (
            "collision_rate", "collision_rate_ci", "travel_time_mean_s", "travel_time_ci_s",
            "successes", "timeouts", "missed_destination", "decision_latency_ms",
        ):  # fmt: skip
            assert key in stats
        outcomes = stats["successes"] + stats["timeouts"] + stats["missed_destination"]
        assert outcomes + stats["collisions"] == 3
    lines = (full_run / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 6
    labels = {json.loads(line)["scenario"] for line in lines}
    assert all(label.startswith("adversarial/scenario-") for label in labels), labels
    assert (full_run / "tradeoff.png").exists() and (full_run / "table.md").exists()
    # The per-scenario summaries split each planner's episodes by the records' label.
    per_scenario = json.loads((full_run / "summary.json").read_text())["per_scenario"]
    assert sorted(per_scenario) == sorted(labels)
    for name, stats in planners.items():
        for key in ("episodes", "collisions", "successes", "timeouts"):
            assert sum(per_scenario[label][name][key] for label in labels) == stats[key]
    assert (full_run / "scenarios.png").exists()
    # Every table names the code that made it.
    from cidjax import __version__
    from cidjax.evaluation.runner import source_sha256

    summary = json.loads((full_run / "summary.json").read_text())
    assert summary["cidjax_version"] == __version__
    assert summary["source_sha256"] == source_sha256() and len(source_sha256()) == 64
    assert (
        f"cidjax {__version__}, source {source_sha256()[:12]}"
        in (full_run / "table.md").read_text()
    )


def test_same_seed_same_table_and_resume(full_run, tmp_path):
    # An interrupted run: one planner, 2 of 3 episodes; then the full run resumes it.
    part = _settings(tmp_path, planners=("reactive",), episodes=2)
    evaluate(part, world_config=TINY_WORLD, show_progress=False)
    evaluate(_settings(tmp_path), world_config=TINY_WORLD, show_progress=False)
    resumed, _ = _table(tmp_path)
    full, _ = _table(full_run)
    assert _without_latency(resumed) == _without_latency(full)
    episodes = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert sorted((e["planner"], e["episode"]) for e in episodes) == sorted(
        (p, i) for p in CHEAP for i in range(3)
    )


def test_bad_input(tmp_path, full_run):
    with pytest.raises(ValueError, match="unknown suite 'highway'.*adversarial"):
        _settings(tmp_path, suite="highway")
    with pytest.raises(ValueError, match="unknown planner.*teleport.*known planners"):
        _settings(tmp_path, planners=("cid", "teleport"))
    with pytest.raises(ValueError, match="episodes must be a positive integer"):
        _settings(tmp_path, episodes=0)
    with pytest.raises(ValueError, match="different configuration.*seed"):
        evaluate(_settings(full_run, seed=8), world_config=TINY_WORLD, show_progress=False)


def test_four_host_devices_give_the_same_results(full_run, tmp_path):
    """The batch split over 4 forced CPU devices, vmapped on each, gives the same episodes as
    one device running them one after another (lax.map)."""
    script = textwrap.dedent(
        f"""
        import dataclasses, json
        import jax
        assert len(jax.local_devices()) == 4, jax.local_devices()
        from cidjax.evaluation.runner import EvalSettings, evaluate
        from cidjax.world.config import default_world_config
        world = dataclasses.replace(default_world_config(), time_limit_s=6.0)
        settings = EvalSettings(suite="adversarial", planners=("reactive",), episodes=3, seed=7,
            out_dir={str(tmp_path)!r}, batch_size=8, chunk_steps=8, gifs=False,
            batch_mode="vmap")
        evaluate(settings, world_config=world, show_progress=False)
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    subprocess.run([sys.executable, "-c", script], check=True, env=env, timeout=600)
    sharded = {
        (r["planner"], r["episode"]): r
        for r in map(json.loads, (tmp_path / "episodes.jsonl").read_text().splitlines())
    }
    single = {
        (r["planner"], r["episode"]): r
        for r in map(json.loads, (full_run / "episodes.jsonl").read_text().splitlines())
    }
    single = {key: r for key, r in single.items() if key[0] == "reactive"}
    assert sharded.keys() == single.keys()
    for key, record in single.items():
        for field in ("outcome", "travel_time_s", "decisions", "lane_changes", "mean_speed_mps"):
            assert sharded[key][field] == record[field], (key, field)


def test_episode_gif_with_beliefs(tmp_path):
    """A kept episode renders to a GIF whose frames cover the whole episode."""
    from PIL import Image

    from cidjax.evaluation.animate import beliefs, gif_name, write_episode_gifs
    from cidjax.evaluation.runner import run_episodes
    from cidjax.inference import load_default_classifiers
    from cidjax.world import render

    settings = _settings(tmp_path, planners=("reactive",), episodes=1, batch_size=2)
    _, traces, _ = run_episodes(
        "reactive", settings, [0], TINY_WORLD, load_default_classifiers(),
        keep_trace=lambda result: True,
    )  # fmt: skip
    assert len(traces) == 1
    record = traces[0].record
    intent_p, style_p = beliefs(traces[0])
    steps = traces[0].result.decisions  # rows: the reset state, then one per step
    assert record.x.shape[0] == steps + 1 == intent_p.shape[0] == style_p.shape[0]
    assert not record.alive[-1] and record.alive[:-1].all()
    assert abs(intent_p[:, 1:].sum(-1) - 1).max() < 1e-3  # beliefs the planner was given
    (path,) = write_episode_gifs(tmp_path, traces, stride=2)
    assert path.name == gif_name(traces[0].result)
    with Image.open(path) as gif:
        assert gif.n_frames == len(render.gif_steps(record, stride=2))


def test_replay_reproduces_a_batched_episode(full_run, tmp_path, capsys):
    """Episode 1 ran second in a batch of 2; replayed alone it gives the same record, and
    the command writes its GIF and per-step JSON."""
    from PIL import Image

    from cidjax.cli import main
    from cidjax.evaluation import replay as replay_module
    from cidjax.evaluation.store import WORLD_FILE, episode_result
    from cidjax.world import render

    # The run saved its (non-default) world; replay rebuilds it from there.
    assert load_world_config(full_run / WORLD_FILE) == TINY_WORLD
    replay = replay_module.replay_episode(full_run, "simmobility", 1)
    assert replay.stored is not None and replay.mismatches == ()
    assert episode_result(replay.result.as_dict()) == episode_result(replay.stored)
    assert replay.result.batch_size == 1 and replay.stored["batch_size"] == 2

    gif, trace = tmp_path / "ep.gif", tmp_path / "ep.json"
    argv = ["replay", str(full_run), "--planner", "simmobility", "--episode", "1"]
    assert main([*argv, "--gif", str(gif), "--json", str(trace)]) == 0
    assert "matches the run's record" in capsys.readouterr().err
    data = json.loads(trace.read_text())
    assert data["meta"]["episode"] == 1 and data["meta"]["planner"] == "simmobility"
    steps = data["meta"]["decisions"]
    assert len(data["intent_probs"]) == len(data["style_probs"]) == steps + 1
    with Image.open(gif) as frames:
        assert frames.n_frames == len(render.gif_steps(replay.trace.record))


def test_replay_bad_input(full_run, tmp_path, capsys):
    from cidjax.cli import main
    from cidjax.evaluation.replay import replay_episode

    with pytest.raises(ValueError, match="planner 'cid' is not in the run.*reactive, simmobility"):
        replay_episode(full_run, "cid", 0, world_config=TINY_WORLD)
    with pytest.raises(ValueError, match=r"episode must be an integer in 0\.\.2.*got 3"):
        replay_episode(full_run, "reactive", 3, world_config=TINY_WORLD)
    with pytest.raises(FileNotFoundError, match="run.json does not exist"):
        replay_episode(tmp_path, "reactive", 0, world_config=TINY_WORLD)
    (tmp_path / "run.json").write_text(json.dumps({"world": "sumo", "planners": ["cid"]}))
    with pytest.raises(ValueError, match="run in the 'sumo' world; replay simulates runs in"):
        replay_episode(tmp_path, "cid", 0, world_config=TINY_WORLD)
    with pytest.raises(ValueError, match="different configuration.*world_config.*replay it with"):
        replay_episode(full_run, "reactive", 0, world_config=default_world_config())
    assert main(["replay", str(full_run), "--planner", "reactive", "--episode", "0",
                 "--gif", str(tmp_path / "x.png")]) == 2  # fmt: skip
    assert "--gif must end in .gif" in capsys.readouterr().err


def test_replay_uses_the_runs_planner_overrides(tmp_path):
    from cidjax.evaluation.replay import read_run, replay_episode, run_settings

    overrides = (("reactive", (("desired_speed_factor", 0.8),)),)
    settings = _settings(tmp_path, planners=("reactive",), episodes=1, planner_overrides=overrides)
    evaluate(settings, world_config=TINY_WORLD, show_progress=False)
    run = read_run(tmp_path)
    assert run_settings(run, tmp_path, "reactive").planner_overrides == overrides
    replay = replay_episode(tmp_path, "reactive", 0, world_config=TINY_WORLD)
    assert replay.stored is not None and replay.mismatches == ()


def test_evaluation_config_keys_and_world(tmp_path):
    """The evaluation YAML: unknown keys and wrong types name the key; `world` (or
    `--world`, which wins) loads a world config file, a missing one is named."""
    from cidjax.cli import build_parser
    from cidjax.commands.evaluate import load_eval_config, world_from_args

    def args_for(text, *flags):
        config = tmp_path / "eval.yaml"
        config.write_text(text)
        return build_parser().parse_args(["evaluate", "--config", str(config), *flags])

    def world_for(text, *flags):
        args = args_for(text, *flags)
        return world_from_args(args, load_eval_config(args.config))

    with pytest.raises(ValueError, match=r"unknown key\(s\) \['wrld'\]; allowed: .*'world'"):
        load_eval_config(args_for("wrld: x.yaml\n").config)
    with pytest.raises(ValueError, match="world must be str, got 3"):
        load_eval_config(args_for("world: 3\n").config)
    with pytest.raises(FileNotFoundError, match="world config not found: .*missing.yaml"):
        world_for(f"world: {tmp_path / 'missing.yaml'}\n")
    assert world_for("seed: 1\n") is None
    save_world_config(TINY_WORLD, tmp_path / "tiny.yaml")
    assert world_for(f"world: {tmp_path / 'tiny.yaml'}\n") == TINY_WORLD
    tiny = str(tmp_path / "tiny.yaml")
    assert world_for(f"world: {tmp_path / 'missing.yaml'}\n", "--world", tiny) == TINY_WORLD


def test_a_plugin_planner_is_evaluated(tmp_path):
    """`--plugin FILE.py` registers a planner of the user's own (examples/custom_planner.py)
    for `cidjax evaluate`; `cidjax replay` without it refuses the name with a hint (with
    it, replay runs the same `import_plugins`). In subprocesses, so that the registration
    does not leak into other tests."""
    plugin = os.path.join(os.path.dirname(__file__), "..", "..", "examples", "custom_planner.py")
    world = tmp_path / "tiny.yaml"
    save_world_config(TINY_WORLD, world)
    out = tmp_path / "run"

    def cli(*argv):
        return subprocess.run(
            [sys.executable, "-m", "cidjax.cli", *argv], capture_output=True, text=True
        )

    done = cli("evaluate", "--plugin", plugin, "--planners", "cautious-follower",
               "--suite", "scenario-2", "--episodes", "1", "--batch-size", "1", "--seed", "3",
               "--world", str(world), "--no-gifs", "--quiet", "--out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stderr
    planners, _ = _table(out)
    assert (
        list(planners) == ["cautious-follower"] and planners["cautious-follower"]["episodes"] == 1
    )
    replay = ("replay", str(out), "--planner", "cautious-follower", "--episode", "0", "--no-gif")
    refused = cli(*replay)
    assert refused.returncode == 2
    assert "unknown planner(s) cautious-follower" in refused.stderr
    assert "--plugin" in refused.stderr
    missing = cli("evaluate", "--plugin", str(tmp_path / "nope.py"), "--out", str(tmp_path / "x"))
    assert missing.returncode == 2
    assert "plugin" in missing.stderr and "no file" in missing.stderr
