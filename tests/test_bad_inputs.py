# ruff: noqa: E501
"""A catalogue of bad inputs: each is refused with exit code 2 and one line
`cidjax <command>: error: <message>` naming the field, before any heavy work (no JAX
compilation) and without writing anything. docs/errors.md lists the same cases."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import pytest

from cidjax import cli, planning
from cidjax.errors import UserError
from cidjax.inference.ngsim import REQUIRED_COLUMNS, load_ngsim
from cidjax.world.scenarios import load_scenario_file

planning.planner_names()  # importing the built-in planners compiles two dtype casts
COMPILES: list[str] = []
jax.monitoring.register_event_duration_secs_listener(
    lambda event, _duration, **_: COMPILES.append(event) if "backend_compile" in event else None
)

TRAIN = (Path(__file__).parents[1] / "configs" / "inference" / "style.yaml").read_text()
SHIPPED_STYLE = Path(__file__).parents[1] / "cidjax" / "inference" / "weights" / "style.npz"
CUT_WEIGHTS = SHIPPED_STYLE.read_bytes()[:2000]
"""The shipped style weights cut short, as a killed copy or download leaves them."""
WORLD = (Path(__file__).parents[1] / "configs" / "world" / "default.yaml").read_text()
RUN = json.dumps({"suite": "adversarial", "planners": ["reactive"], "episodes": 2, "seed": 0})

# id: (argv, files to create under tmp (relative path -> text), message regex)
CASES = {
    # cidjax evaluate: flags
    "evaluate-missing-config": (["evaluate", "--config", "none.yaml"], {}, r"evaluation config none.yaml does not exist"),
    "evaluate-unknown-suite": (["evaluate", "--suite", "rush-hour"], {}, r"unknown suite 'rush-hour'; allowed: adversarial, normal"),
    "evaluate-unknown-planner": (["evaluate", "--planners", "reactive,tesla"], {}, r"unknown planner\(s\) tesla; known planners: cid,"),
    "evaluate-repeated-planner": (["evaluate", "--planners", "reactive,reactive"], {}, r"planners must not repeat"),
    "evaluate-zero-episodes": (["evaluate", "--episodes", "0"], {}, r"episodes must be a positive integer, got 0"),
    "evaluate-missing-classifiers": (["evaluate", "--classifiers", "weights"], {}, r"classifiers folder weights does not exist \(it must hold intent.npz and style.npz\)"),
    "evaluate-classifiers-without-style": (["evaluate", "--classifiers", "w"], {"w/intent.npz": "x"}, r"w/intent.npz"),
    "evaluate-negative-seed": (["evaluate", "--seed", "-1"], {}, r"seed must be a non-negative integer, got -1"),
    "evaluate-zero-batch": (["evaluate", "--batch-size", "0"], {}, r"batch_size must be a positive integer"),
    "evaluate-out-is-a-file": (["evaluate", "--planners", "reactive", "--out", "f.txt"], {"f.txt": "keep"}, r"--out 'f.txt' exists and is not a folder"),
    "evaluate-missing-plugin-file": (["evaluate", "--plugin", "mine.py"], {}, r"plugin 'mine.py': no file mine.py"),
    "evaluate-missing-plugin-module": (["evaluate", "--plugin", "no_such_pkg.planners"], {}, r"plugin 'no_such_pkg.planners': cannot import no_such_pkg.planners"),
    "evaluate-executor-on-sumo": (["evaluate", "--world", "sumo", "--executor", "ray"], {}, r"--executor is a setting of cidjax's own world; --world sumo runs its episodes in this process"),
    "evaluate-address-without-ray": (["evaluate", "--executor", "local", "--address", "auto"], {}, r"--address is a setting of --executor ray; got --executor local"),
    "evaluate-negative-workers": (["evaluate", "--workers", "-2"], {}, r"workers must be a non-negative integer, got -2"),
    "evaluate-missing-world": (["evaluate", "--world", "w.yaml"], {}, r"world config not found: w.yaml"),
    # evaluation YAML
    "eval-yaml-unknown-key": (["evaluate", "--config", "e.yaml"], {"e.yaml": "episode: 3\n"}, r"unknown key\(s\) \['episode'\]; allowed: \['batch_mode',"),
    "eval-yaml-wrong-type": (["evaluate", "--config", "e.yaml"], {"e.yaml": "episodes: ten\n"}, r"episodes must be int, got 'ten'"),
    "eval-yaml-bool-for-int": (["evaluate", "--config", "e.yaml"], {"e.yaml": "seed: true\n"}, r"seed must be int, got True"),
    "eval-yaml-not-a-mapping": (["evaluate", "--config", "e.yaml"], {"e.yaml": "- suite\n"}, r"expected a mapping of settings, got list"),
    "eval-yaml-invalid": (["evaluate", "--config", "e.yaml"], {"e.yaml": "suite: [adversarial\n"}, r"evaluation config e.yaml is not valid YAML"),
    "eval-yaml-batch-mode": (["evaluate", "--config", "e.yaml"], {"e.yaml": "batch_mode: pmap\n"}, r"batch_mode must be one of \('map', 'vmap'\), got 'pmap'"),
    "eval-yaml-plugin-not-a-name": (["evaluate", "--config", "e.yaml"], {"e.yaml": "plugins: [3]\n"}, r"plugins must be file paths or module names, got 3"),
    "eval-yaml-overrides-not-a-mapping": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planner_overrides: {reactive: 3}\n"}, r"planner_overrides.reactive must be a mapping of settings, got 3"),
    "eval-yaml-planners-not-a-list": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: reactive\n"}, r"planners must be list, got 'reactive'"),
    # planner configs (planner_overrides of the evaluation YAML)
    "planner-unknown-setting": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: [reactive]\nplanner_overrides: {reactive: {speed: 3}}\n"}, r"planner reactive: .*unknown ReactiveConfig setting\(s\) speed; allowed: accel,"),
    "planner-out-of-range": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: [reactive]\nplanner_overrides: {reactive: {accel: -1.0}}\n"}, r"planner reactive: ReactiveConfig.accel must be finite and >= 0, got -1.0"),
    "planner-wrong-type": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: [reactive]\nplanner_overrides: {reactive: {return_to_destination: 1}}\n"}, r"ReactiveConfig.return_to_destination must be true or false, got 1"),
    "planner-wrong-length": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: [simmobility]\nplanner_overrides: {simmobility: {cf_accel: [1, 2]}}\n"}, r"SimMobilityConfig.cf_accel must be a list of 4 numbers \(alpha, beta, gamma, lambda\)"),
    "planner-cid-out-of-range": (["evaluate", "--config", "e.yaml"], {"e.yaml": "planners: [cid]\nplanner_overrides: {cid: {discount: 2.0}}\n"}, r"planner cid: SearchParams.discount must be in \(0, 1\] or None, got 2.0"),
    # world YAML
    "world-unknown-key": (["simulate", "--config", "w.yaml"], {"w.yaml": WORLD + "gravity: 9.8\n"}, r"unknown key\(s\) \['gravity'\] in world; allowed:"),
    "world-wrong-type": (["simulate", "--config", "w.yaml"], {"w.yaml": WORLD.replace("max_vehicles: 12", "max_vehicles: many")}, r"world.max_vehicles must be an integer, got 'many'"),
    "world-out-of-range": (["simulate", "--config", "w.yaml"], {"w.yaml": WORLD.replace("substeps: 5", "substeps: 0")}, r"world.substeps must be an integer >= 1, got 0"),
    "world-section-unknown-key": (["simulate", "--config", "w.yaml"], {"w.yaml": WORLD.replace("  a_max: 2.0", "  a_maximum: 2.0")}, r"unknown key\(s\) \['a_maximum'\] in world.ego"),
    "world-via-evaluate": (["evaluate", "--planners", "reactive", "--world", "w.yaml"], {"w.yaml": "[1, 2]\n"}, r"w.yaml must be a mapping at the top level"),
    # cidjax simulate
    "simulate-unknown-scenario": (["simulate", "--scenario", "scenario-9"], {}, r"unknown scenario 'scenario-9'; known scenarios: adversarial,"),
    "simulate-negative-seed": (["simulate", "--seed", "-2"], {}, r"--seed must be >= 0, got -2"),
    "simulate-zero-steps": (["simulate", "--steps", "0"], {}, r"--steps must be in 1..100000, got 0"),
    "simulate-json-suffix": (["simulate", "--json", "out.txt"], {}, r"--json must end in .json, got 'out.txt'"),
    "simulate-render-suffix": (["simulate", "--render", "out.png"], {}, r"--render must end in .gif, got 'out.png'"),
    "simulate-strip-folder-missing": (["simulate", "--strip", "no/dir/s.png"], {}, r"--strip: directory of 'no/dir/s.png' does not exist"),
    "simulate-missing-world": (["simulate", "--config", "none.yaml"], {}, r"world config not found: none.yaml"),
    # cidjax train (inference training YAML)
    "train-missing-config": (["train", "none.yaml"], {}, r"config file not found: none.yaml"),
    "train-unknown-key": (["train", "t.yaml"], {"t.yaml": TRAIN + "learning_rate: 0.1\n"}, r"unknown config key learning_rate; allowed keys: \['batch_size',"),
    "train-unknown-nested-key": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("  hidden: 64", "  hiden: 64")}, r"unknown config key model.hiden; allowed keys: \['deltas', 'head', 'hidden'"),
    "train-wrong-type": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("epochs: 40", "epochs: forty")}, r"epochs must be an integer; got 'forty'"),
    "train-bad-choice": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("name: adam", "name: sgdm")}, r"optimizer.name must be one of \[.*\]; got 'sgdm'"),
    "train-out-of-range": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("learning_rate: 0.01", "learning_rate: -0.01")}, r"optimizer.learning_rate must be > 0; got -0.01"),
    "train-fractions": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("split: [0.8, 0.1, 0.1]", "split: [0.8, 0.1, 0.2]")}, r"dataset.split must be 3 fractions >= 0 summing to 1"),
    "train-missing-world": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("  generator: world\n", "  generator: world\n  world: none.yaml\n")}, r"dataset.world 'none.yaml': world config not found: none.yaml"),
    "train-invalid-world": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("  generator: world\n", "  generator: world\n  world: w.yaml\n"), "w.yaml": WORLD + "gravity: 9.8\n"}, r"dataset.world 'w.yaml': unknown key\(s\) \['gravity'\] in world; allowed:"),
    "train-world-not-a-string": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("  generator: world\n", "  generator: world\n  world: [human]\n")}, r"dataset.world must be a string; got \['human'\]"),
    "train-desired-speed-range": (["train", "t.yaml"], {"t.yaml": TRAIN.replace("  generator: world\n", "  generator: world\n  desired_speed: [14, 4]\n")}, r"dataset.desired_speed must be \[lo, hi\] with 0 < lo <= hi m/s; got \[14.0, 4.0\]"),
    "train-invalid-yaml": (["train", "t.yaml"], {"t.yaml": "task: [style\n"}, r"config t.yaml is not valid YAML"),
    "train-export-suffix": (["train", "t.yaml", "--export", "w.pt"], {"t.yaml": TRAIN}, r"--export must end in .npz, got 'w.pt'"),
    "train-workdir-is-a-file": (["train", "t.yaml", "--workdir", "f.txt"], {"t.yaml": TRAIN, "f.txt": "keep"}, r"--workdir 'f.txt' exists and is not a folder"),
    "train-workdir-other-config": (["train", "t.yaml", "--workdir", "w"], {"t.yaml": TRAIN, "w/metrics.json": '{"fingerprint": "0123"}'}, r"--workdir w holds a run of another config \(fingerprint 0123 != \w+\); use a fresh --workdir"),
    # cidjax classify-report (weights files)
    "report-tsf-trees": (["classify-report", "--task", "style", "--tsf-trees", "0"], {}, r"--tsf-trees must be >= 1; got 0"),
    "report-tsf-max-train": (["classify-report", "--task", "style", "--tsf-max-train", "5"], {}, r"--tsf-max-train must be >= 10; got 5"),
    "report-config-of-other-task": (["classify-report", "--task", "intent", "--config", "t.yaml"], {"t.yaml": TRAIN}, r"--config t.yaml is a 'style' config, not 'intent'"),
    "report-missing-weights": (["classify-report", "--task", "style", "--weights", "none.npz"], {}, r"classifier checkpoint not found: none.npz \(train one with `cidjax train CONFIG`\)"),
    "report-weights-truncated": (["classify-report", "--task", "style", "--weights", "w.npz"], {"w.npz": CUT_WEIGHTS}, r"w.npz is not a cidjax classifier file \(truncated or corrupted: File is not a zip file\)"),
    "report-weights-not-npz": (["classify-report", "--task", "style", "--weights", "w.npz"], {"w.npz": "not weights"}, r"w.npz is not a cidjax classifier file"),
    "report-workdir-without-weights": (["classify-report", "--task", "style", "--weights", "run"], {"run/metrics.json": "{}"}, r"classifier checkpoint not found: run/classifier.npz"),
    "report-json-suffix": (["classify-report", "--task", "style", "--json", "r.csv"], {}, r"--json must end in .json, got 'r.csv'"),
    "report-out-is-a-file": (["classify-report", "--task", "style", "--out", "f.txt"], {"f.txt": "keep"}, r"--out 'f.txt' exists and is not a folder"),
    # cidjax pomdp-bench
    "pomdp-zero-episodes": (["pomdp-bench", "--problem", "tiger", "--trials", "3", "--episodes", "0"], {}, r"--episodes must be >= 1, got 0"),
    "pomdp-zero-depth": (["pomdp-bench", "--problem", "tiger", "--trials", "3", "--depth", "0"], {}, r"--depth must be >= 1, got 0"),
    "pomdp-zero-time": (["pomdp-bench", "--problem", "tiger", "--time-per-move", "0"], {}, r"--time-per-move must be > 0 seconds, got 0.0"),
    "pomdp-unknown-problem": (["pomdp-bench", "--problem", "tigre", "--trials", "3", "--episodes", "1"], {}, r"problem must be one of tiger, rocksample-7-8, .*; got 'tigre'"),
    "pomdp-missing-problem-file": (["pomdp-bench", "--problem", "mine.py:P", "--trials", "3", "--episodes", "1"], {}, r"problem 'mine.py:P': no file mine.py"),
    # cidjax pool
    "pool-not-a-run": (["pool", "a", "--out", "p"], {"a/notes.txt": "x"}, r"a is not an evaluation folder: it needs run.json and episodes.jsonl"),
    "pool-out-is-a-run": (["pool", "a", "--out", "a"], {"a/run.json": RUN, "a/episodes.jsonl": ""}, r"pool: --out a is one of the runs to pool; choose another folder"),
    "pool-out-holds-a-run": (["pool", "a", "--out", "b"], {"a/run.json": RUN, "a/episodes.jsonl": "", "b/run.json": RUN}, r"pool: --out b holds an evaluation run \(run.json\)"),
    # cidjax replay
    "replay-missing-run": (["replay", "none", "--planner", "reactive", "--episode", "0"], {}, r"none/run.json does not exist; pass a folder written by `cidjax evaluate --out`"),
    "replay-planner-not-in-run": (["replay", "a", "--planner", "cid", "--episode", "0"], {"a/run.json": RUN}, r"planner 'cid' is not in the run a; it ran: reactive"),
    "replay-episode-out-of-range": (["replay", "a", "--planner", "reactive", "--episode", "2"], {"a/run.json": RUN}, r"--episode must be in 0..1 \(the run's episodes\), got 2"),
    "replay-zero-stride": (["replay", "a", "--planner", "reactive", "--episode", "0", "--stride", "0"], {"a/run.json": RUN}, r"--stride must be >= 1, got 0"),
    "replay-gif-suffix": (["replay", "a", "--planner", "reactive", "--episode", "0", "--gif", "e.png"], {"a/run.json": RUN}, r"--gif must end in .gif, got 'e.png'"),
    "replay-json-is-a-folder": (["replay", "a", "--planner", "reactive", "--episode", "0", "--json", "d.json"], {"a/run.json": RUN, "d.json/x": ""}, r"--json 'd.json' is a folder; name a file"),
    # plugins
    "plugin-missing-module-replay": (["replay", "a", "--planner", "reactive", "--episode", "0", "--plugin", "nope_mod"], {"a/run.json": RUN}, r"plugin 'nope_mod': cannot import nope_mod"),
}  # fmt: skip

ARGPARSE_CASES = {
    "evaluate-episodes-not-an-int": (["evaluate", "--episodes", "ten"], r"^cidjax evaluate: error: argument --episodes: invalid int value: 'ten'"),
    "pomdp-two-budgets": (["pomdp-bench", "--problem", "tiger", "--trials", "3", "--time-per-move", "1"], r"^cidjax pomdp-bench: error: argument --time-per-move: not allowed with argument --trials"),
    "scenarios-extra-argument": (["scenarios", "extra"], r"^cidjax: error: unrecognized arguments: extra"),
    "replay-missing-planner": (["replay", "a", "--episode", "0"], r"^cidjax replay: error: the following arguments are required: --planner"),
}  # fmt: skip

NGSIM_HEADER = ",".join(REQUIRED_COLUMNS)
SCENARIO = "road: {num_lanes: 2, length: 700.0, speed_limit: 13.0, goal_x: 650.0, dest_lane: 0}\n"
SCENARIO += "ego: {x: 20.0, lane: 0, speed: 10.0}\n"

# Loaders no command reads yet (scenario files, NGSIM CSV): they raise the UserError
# that the CLI reports as above. id: (loader, file text, message regex)
FILE_CASES = {
    "scenario-missing-file": (load_scenario_file, None, r"scenario file not found: .*s.yaml"),
    "scenario-not-a-mapping": (load_scenario_file, "[1, 2]\n", r"scenario file .*s.yaml must hold a mapping"),
    "scenario-unknown-kind": (load_scenario_file, "kind: random\n", r"scenario 's'.kind must be one of \['fixed', 'mixture', 'traffic'\], got 'random'"),
    "scenario-unknown-key": (load_scenario_file, SCENARIO + "vehicles: []\nweather: rain\n", r"unknown key\(s\) \['weather'\] in scenario 's'; allowed:"),
    "scenario-bad-style": (load_scenario_file, SCENARIO + "vehicles: [{x: 60.0, lane: 0, speed: 5.0, style: CALM}]\n", r"style must be one of \['NORMAL', .*\], got 'CALM'"),
    "ngsim-missing-file": (load_ngsim, None, r"NGSIM file not found: .*s.yaml"),
    "ngsim-empty": (load_ngsim, "", r"s.yaml: empty file \(no header\)"),
    "ngsim-missing-column": (load_ngsim, "Vehicle_ID,Frame_ID\n1,1\n", r"missing NGSIM column\(s\) \[.*'Local_X'"),
    "ngsim-no-rows": (load_ngsim, NGSIM_HEADER + "\n", r"s.yaml: no data rows"),
    "ngsim-not-a-number": (load_ngsim, NGSIM_HEADER + "\n" + ",".join("x" if c == "Local_X" else "1" for c in REQUIRED_COLUMNS) + "\n", r"s.yaml:2: column Local_X is not a number: 'x'"),
    "ngsim-short-row": (load_ngsim, NGSIM_HEADER + "\n1,2\n", r"s.yaml:2: 2 values, the header has"),
}  # fmt: skip


def _snapshot(root: Path) -> dict[str, bytes | None]:
    """Every path under `root` with the bytes of each file (None for a folder)."""
    return {
        str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
        for p in sorted(root.rglob("*"))
    }


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty current folder (default outputs such as results/ land in it)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize("case", CASES)
def test_bad_input_is_one_line_exit_2_nothing_written(case, workdir, capsys):
    argv, files, message = CASES[case]
    for name, text in files.items():
        (workdir / name).parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            (workdir / name).write_bytes(text)
        else:
            (workdir / name).write_text(text)
    before, compiles = _snapshot(workdir), len(COMPILES)
    assert cli.main(argv) == 2
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1, err
    prefix = f"cidjax {argv[0]}: error: "
    assert lines[0].startswith(prefix), err
    assert re.search(message, lines[0][len(prefix) :]), err
    assert "Traceback" not in out + err
    assert _snapshot(workdir) == before
    assert len(COMPILES) == compiles, COMPILES[compiles:]


@pytest.mark.parametrize("case", ARGPARSE_CASES)
def test_bad_flags_are_argparse_errors(case, workdir, capsys):
    argv, message = ARGPARSE_CASES[case]
    before = _snapshot(workdir)
    with pytest.raises(SystemExit) as done:
        cli.main(argv)
    assert done.value.code == 2
    err = capsys.readouterr().err
    last = err.splitlines()[-1]
    assert re.search(message, last), err
    assert "Traceback" not in err
    assert _snapshot(workdir) == before


@pytest.mark.parametrize("case", FILE_CASES)
def test_bad_files_raise_user_errors(case, tmp_path):
    loader, text, message = FILE_CASES[case]
    path = tmp_path / "s.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(UserError, match=message):
        loader(path)


def test_a_programming_error_shows_its_traceback(monkeypatch, capsys):
    """A KeyError inside a command is a bug: it propagates (the console script then
    prints its traceback, exit 1), it is not reported as a one-line user error."""
    from cidjax.commands import scenarios

    def broken(args):
        del args
        return {}["missing"]

    monkeypatch.setattr(scenarios, "run", broken)
    with pytest.raises(KeyError, match="missing"):
        cli.main(["scenarios"])
    assert "error:" not in capsys.readouterr().err


def test_a_plain_value_error_is_not_a_user_error(monkeypatch):
    from cidjax.world import scenarios

    def broken():
        raise ValueError("shape mismatch inside the library")

    monkeypatch.setattr(scenarios, "list_scenarios", broken)
    with pytest.raises(ValueError, match="shape mismatch"):
        cli.main(["scenarios"])


def test_the_console_script_prints_the_traceback_and_exits_1(tmp_path):
    plugin = tmp_path / "buggy.py"
    plugin.write_text("SETTINGS = {}\nSETTINGS['speed']\n")
    done = subprocess.run(
        [sys.executable, "-m", "cidjax.cli", "evaluate", "--plugin", str(plugin)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**os.environ, "CIDJAX_COMPILE_CACHE": "off"},
        check=False,
    )
    assert done.returncode == 1
    assert "Traceback" in done.stderr and "KeyError: 'speed'" in done.stderr
    assert "error:" not in done.stderr.splitlines()[-1].split("KeyError")[0]
    assert not (tmp_path / "results").exists()
