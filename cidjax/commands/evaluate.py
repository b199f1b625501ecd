"""`cidjax evaluate`: batch evaluation of planners on a scenario suite (Tables II and III)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cidjax.commands import add_command, check_output_dir, split_names, user_input
from cidjax.errors import UserError, UserFileNotFoundError

if TYPE_CHECKING:
    from cidjax.evaluation.executor import ExecutorSpec
    from cidjax.evaluation.runner import EvalSettings
    from cidjax.world.config import WorldConfig

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "evaluation" / "default.yaml"

CONFIG_KEYS = {
    "suite": str,
    "planners": list,
    "episodes": int,
    "seed": int,
    "batch_size": int,
    "chunk_steps": int,
    "out": str,
    "gifs": bool,
    "planner_overrides": dict,
    "batch_mode": str,
    "world": str,
    "classifiers": str,
    "plugins": list,
    "executor": str,
    "workers": int,
}


def load_eval_config(path: Path | str, extra_keys: dict[str, type] | None = None) -> dict[str, Any]:
    """Read an evaluation YAML; unknown keys or wrong types are errors naming the key
    (`extra_keys`: more allowed keys and their types, e.g. a sweep's `grid`)."""
    allowed = {**CONFIG_KEYS, **(extra_keys or {})}
    import yaml

    path = Path(path)
    if not path.is_file():
        raise UserFileNotFoundError(f"evaluation config {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise UserError(f"evaluation config {path} is not valid YAML: {error}") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a mapping of settings, got {type(data).__name__}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise UserError(f"{path}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    for key, value in data.items():
        expected = allowed[key]
        if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
            raise UserError(f"{path}: {key} must be {expected.__name__}, got {value!r}")
    for name, settings in data.get("planner_overrides", {}).items():
        if not isinstance(settings, dict):
            raise UserError(
                f"{path}: planner_overrides.{name} must be a mapping of settings, got {settings!r}"
            )
    return data


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """--executor, --workers and --address (of `evaluate` and `sweep`)."""
    parser.add_argument(
        "--executor",
        choices=("serial", "local", "ray"),
        help="where the episodes run: local (default: one worker process per core, each "
        "pinned to its core), serial (in this process) or ray (Ray actors, extra ray; "
        "see --address); the records are the same whichever (config: executor)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of --executor local or ray, >= 0 (default 0: one per core, "
        "or per CPU of the Ray cluster; config: workers)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="with --executor ray: a running Ray cluster, e.g. 10.0.0.5:6379 or auto "
        "(default: start a local Ray instance)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = add_command(
        subparsers,
        "evaluate",
        help="run planners on a scenario suite; tables, plots, GIFs",
        description=(
            "Run every planner on the same episodes of a scenario suite and compare their "
            "collision rate and travel time (the paper's Tables II and III). Writes into "
            "--out: episodes.jsonl as episodes finish (rerun the same command to resume an "
            "interrupted run), then summary.json, table.md (also per scenario), table.csv, "
            "tradeoff.png, scenarios.png and GIFs (gifs/); prints the table. Settings come "
            "from --config; the flags override it. Without arguments: a short adversarial "
            "comparison of all planners, 2 episodes each, into results/evaluate "
            "(configs/evaluation/default.yaml)."
        ),
        examples=(
            "cidjax evaluate",
            "cidjax evaluate --suite adversarial --episodes 100 --seed 0 --out results/adversarial",
            "# the paper's Table III run (100 episodes per planner)",
            "cidjax evaluate --config configs/evaluation/paper.yaml --suite normal "
            "--out results/normal",
            "# a planner of your own next to a built-in one",
            "cidjax evaluate --plugin examples/custom_planner.py --planners "
            "cautious-follower,reactive --suite scenario-2 --episodes 4 --no-gifs",
        ),
    )
    parser.add_argument(
        "--config",
        default=str(DEFAULT_CONFIG),
        metavar="EVAL.yaml",
        help="evaluation settings (default: the shipped configs/evaluation/default.yaml; "
        "configs/evaluation/paper.yaml is the paper's run)",
    )
    parser.add_argument(
        "--suite",
        help="adversarial, normal or one scenario, scenario-1 .. scenario-5 (see `cidjax "
        "scenarios`; default: the config's suite)",
    )
    parser.add_argument(
        "--planners",
        metavar="NAME,NAME",
        help="comma-separated planner names, e.g. cid,reactive (default: the config's "
        "planners; the shipped configs list all seven built-in ones)",
    )
    parser.add_argument(
        "--episodes",
        type=int,
        metavar="N",
        help="episodes per planner, > 0 (default: the config's; 2 in default.yaml)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        help="seed of the run, >= 0; the same seed gives the same episodes and table "
        "(default: the config's; 0)",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default: the config's; results/evaluate in default.yaml)",
    )
    parser.add_argument(
        "--batch-size",
        type=int,
        metavar="N",
        help="episodes run at once, > 0 (default: the config's batch_size)",
    )
    add_executor_arguments(parser)
    parser.add_argument(
        "--classifiers",
        metavar="DIR",
        help="folder holding the intent.npz and style.npz the planners' beliefs come from "
        "(default: the config's classifiers, else the shipped cidjax/inference/weights); "
        "cidjax/inference/weights/human holds those trained in configs/world/human.yaml",
    )
    parser.add_argument(
        "--world",
        metavar="WORLD.yaml|highway-env|sumo",
        help="world config the episodes run in (default: the shipped "
        "configs/world/default.yaml), or highway-env: run in highway-env's highway-v0 or "
        "merge-v0 (extra highway), e.g. `--world highway-env --scenario merge --episodes 40`: "
        "CID, optimistic, lane keeping and highway-env's IDM/MOBIL ego by default; see "
        "--scenario, --traffic and docs/highway-env.md; or sumo: the same suites and "
        "planners in Eclipse SUMO (extra sumo; SUMO's drivers; also the planner lane-keep), "
        "e.g. `--world sumo --suite scenario-1 --episodes 2`, into results/sumo/<suite> by "
        "default; see docs/sumo.md",
    )
    parser.add_argument(
        "--scenario",
        help="with --world highway-env: highway (highway-v0, 3 lanes, 15 vehicles) or merge "
        "(merge-v0) (default: highway)",
    )
    parser.add_argument(
        "--traffic",
        help="with --world highway-env: erratic (30 %% erratic drivers of cidjax's styles), "
        "normal (cidjax's normal style only) or highway-env (its own IDM vehicles) "
        "(default: erratic)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="with --world highway-env: seconds per episode, > 0 (default: the scenario's, "
        "20 for highway, 40 for merge)",
    )
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="FILE.py|MODULE",
        help="import this first (repeatable): code that registers planners of your own with "
        "cidjax.planning.register_planner (see examples/custom_planner.py)",
    )
    parser.add_argument(
        "--no-gifs", action="store_true", help="skip the animated GIFs (config: gifs: false)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace, config: dict[str, Any]):
    """`EvalSettings` from `config` (the `--config` file, `load_eval_config`) overridden
    by the flags."""
    from cidjax.evaluation.runner import EvalSettings

    config = dict(config)
    if args.suite is not None:
        config["suite"] = args.suite
    if args.planners is not None:
        config["planners"] = split_names(args.planners)
    for flag, key in (("episodes", "episodes"), ("seed", "seed"), ("out", "out")):
        if getattr(args, flag) is not None:
            config[key] = getattr(args, flag)
    if args.batch_size is not None:
        config["batch_size"] = args.batch_size
    if args.no_gifs:
        config["gifs"] = False
    overrides = config.get("planner_overrides", {}) or {}
    return EvalSettings(
        suite=config.get("suite", "adversarial"),
        planners=tuple(config.get("planners", ())),
        episodes=config.get("episodes", 10),
        seed=config.get("seed", 0),
        out_dir=config.get("out", "results/evaluate"),
        batch_size=config.get("batch_size", 8),
        chunk_steps=config.get("chunk_steps", 40),
        planner_overrides=tuple(
            (name, tuple(sorted(kv.items()))) for name, kv in sorted(overrides.items())
        ),
        gifs=config.get("gifs", True),
        batch_mode=config.get("batch_mode", "map"),
    )


def executor_from_args(
    args: argparse.Namespace, config: dict[str, Any], plugins: list[str]
) -> ExecutorSpec:
    """The `ExecutorSpec` of `--executor/--workers/--address` over the config's
    `executor`/`workers` (default: local, one worker per core); workers import
    `plugins` (the config's and --plugin's)."""
    from cidjax.evaluation.executor import ExecutorSpec

    kind = args.executor or config.get("executor", "local")
    workers = args.workers if args.workers is not None else config.get("workers", 0)
    if args.address is not None and kind != "ray":
        raise UserError(f"--address is a setting of --executor ray; got --executor {kind}")
    return ExecutorSpec(kind=kind, workers=workers, address=args.address, plugins=tuple(plugins))


def classifiers_from_args(args: argparse.Namespace, config: dict[str, Any]) -> Any:
    """The `Classifiers` in the folder of `--classifiers`, else of `config`'s
    `classifiers` key, else None (the shipped ones). Relative to the current folder."""
    from cidjax.inference.online import load_classifiers

    folder = args.classifiers or config.get("classifiers")
    if not folder:
        return None
    folder = Path(folder)
    if not folder.is_dir():
        raise UserFileNotFoundError(
            f"classifiers folder {folder} does not exist (it must hold intent.npz and style.npz)"
        )
    return load_classifiers(folder / "intent.npz", folder / "style.npz")


def world_from_args(args: argparse.Namespace, config: dict[str, Any]) -> WorldConfig | None:
    """The `WorldConfig` of `--world`, else of `config`'s `world` key, else None (the
    shipped world). A relative path is taken from the current folder, like `out`."""
    from cidjax.world.config import load_world_config

    path = args.world or config.get("world")
    return load_world_config(path) if path else None


def check_planners(settings: EvalSettings) -> None:
    """Build every planner of the run with its overrides, so that an unknown setting or a
    bad value is refused before any episode runs."""
    from cidjax.planning import make_planner, planner_names

    for name in settings.planners or planner_names():
        try:
            make_planner(name, **settings.overrides_for(name))
        except ValueError as error:
            raise UserError(f"planner {name}: {error}") from error


HIGHWAY_ENV = "highway-env"
"""`--world` value of the highway-env world (`cidjax.external.highway_env`)."""


def highway_settings_from_args(args: argparse.Namespace, config: dict[str, Any]):
    """`HighwaySettings` of `--world highway-env`: the config's episodes, seed and planner
    overrides, overridden by the flags; the egos are `--planners` or the highway-env
    default (cid, optimistic, idm-mobil, lane-keep); --out defaults to
    results/highway-env/<scenario>-<traffic>."""
    from cidjax.external.highway_env.evaluate import DEFAULT_EGOS, HighwaySettings

    scenario = args.scenario or "highway"
    traffic = args.traffic or "erratic"
    overrides = config.get("planner_overrides", {}) or {}
    return HighwaySettings(
        scenario=scenario,
        traffic=traffic,
        planners=tuple(split_names(args.planners)) if args.planners else DEFAULT_EGOS,
        episodes=args.episodes if args.episodes is not None else config.get("episodes", 10),
        seed=args.seed if args.seed is not None else config.get("seed", 0),
        out_dir=args.out or f"results/highway-env/{scenario}-{traffic}",
        duration_s=args.duration,
        planner_overrides=tuple(
            (name, tuple(sorted(kv.items()))) for name, kv in sorted(overrides.items())
        ),
    )


def run_highway_env(args: argparse.Namespace, config: dict[str, Any]) -> int:
    """`cidjax evaluate --world highway-env`."""
    try:
        from cidjax.external.highway_env.evaluate import evaluate as evaluate_highway
    except ImportError as error:
        raise UserError(
            f"--world highway-env needs the highway extra: pip install 'cidjax[highway]' ({error})"
        ) from None
    settings = highway_settings_from_args(args, config)
    check_output_dir("--out", settings.out_dir)
    return _print_results(evaluate_highway(settings, show_progress=not args.quiet), settings)


def run_sumo(args: argparse.Namespace, config: dict[str, Any]) -> int:
    """`cidjax evaluate --world sumo`: the config's suite, planners, episodes, seed, planner
    overrides and gifs, overridden by the flags; --out defaults to results/sumo/<suite>."""
    from cidjax.external.sumo.evaluate import SumoSettings
    from cidjax.external.sumo.evaluate import evaluate as evaluate_sumo
    from cidjax.external.sumo.runtime import import_libsumo

    import_libsumo()  # a UserError naming pip install 'cidjax[sumo]' when it is missing
    for flag in ("scenario", "traffic", "duration"):
        if getattr(args, flag, None) is not None:
            raise UserError(f"--{flag} is a setting of --world {HIGHWAY_ENV}, not of --world sumo")
    suite = args.suite or config.get("suite", "adversarial")
    overrides = config.get("planner_overrides", {}) or {}
    settings = SumoSettings(
        suite=suite,
        planners=tuple(split_names(args.planners) if args.planners else config["planners"]),
        episodes=args.episodes if args.episodes is not None else config.get("episodes", 2),
        seed=args.seed if args.seed is not None else config.get("seed", 0),
        out_dir=args.out or f"results/sumo/{suite}",
        planner_overrides=tuple(
            (name, tuple(sorted(kv.items()))) for name, kv in sorted(overrides.items())
        ),
        gifs=config.get("gifs", True) and not args.no_gifs,
    )
    check_output_dir("--out", settings.out_dir)
    return _print_results(evaluate_sumo(settings, show_progress=not args.quiet), settings)


def _print_results(summary: dict[str, Any], settings: Any) -> int:
    """Print an external world's table and where its files are."""
    print(summary["table_markdown"])
    names = ", ".join(Path(path).name for path in summary["paths"].values())
    print(f"results in {settings.out_dir}/ ({names})")
    return 0


def run(args: argparse.Namespace) -> int:
    from cidjax.evaluation.report import report_markdown
    from cidjax.evaluation.runner import code_label, evaluate
    from cidjax.plugins import import_plugins

    config = load_eval_config(args.config)
    plugins = [*config.get("plugins", []), *args.plugin]
    import_plugins(plugins)
    if args.world in (HIGHWAY_ENV, "sumo"):
        for flag in ("executor", "workers", "address"):
            if getattr(args, flag, None) is not None:
                raise UserError(
                    f"--{flag} is a setting of cidjax's own world; --world {args.world} "
                    "runs its episodes in this process"
                )
    if args.world == HIGHWAY_ENV:
        return run_highway_env(args, config)
    if args.world == "sumo":
        return run_sumo(args, config)
    for flag in ("scenario", "traffic", "duration"):
        if getattr(args, flag, None) is not None:
            raise UserError(f"--{flag} is a setting of --world {HIGHWAY_ENV}; got no such --world")
    with user_input():
        settings = settings_from_args(args, config)
        world_config = world_from_args(args, config)
        classifiers = classifiers_from_args(args, config)
        executor = executor_from_args(args, config, plugins)
    check_planners(settings)
    check_output_dir("--out", settings.out_dir)
    summary = evaluate(
        settings,
        world_config=world_config,
        classifiers=classifiers,
        show_progress=not args.quiet,
        executor=executor,
    )
    title = f"{settings.suite} suite, seed {settings.seed} ({code_label()})"
    print(report_markdown(summary["planners"], title, summary["per_scenario"]))
    names = ", ".join(Path(path).name for path in summary["paths"].values())
    print(f"results in {settings.out_dir}/ ({names})")
    return 0
