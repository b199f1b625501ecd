"""Sweeps: one evaluation per point of a grid over planner settings, and the result as
a table and a plot.

Every point runs `evaluate` with the grid's values set on every planner of the sweep
(over the base `planner_overrides`), into `DIR/<point>/` (e.g.
`DIR/num_scenarios=8,num_trials=1/`), on the same episodes and the same executor as
the others; a rerun resumes each point's folder. `sweep.json`, `sweep.csv` and
`sweep.png` (collision rate and travel time against the grid's first setting, one line
per planner and value of the other settings) are written at the end.

The importance-sampling ablation is `configs/evaluation/is_ablation.yaml`: cid and
cid-despot (the same search without IS) over K.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cidjax.errors import UserError
from cidjax.evaluation.executor import ExecutorSpec
from cidjax.evaluation.runner import EvalSettings, evaluate
from cidjax.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from cidjax.world.config import WorldConfig

COLUMNS = (
    "point",
    "planner",
    "episodes",
    "collisions",
    "collision_rate",
    "collision_rate_ci_low",
    "collision_rate_ci_high",
    "successes",
    "travel_time_mean_s",
)


def grid_points(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, the first setting varying slowest."""
    if not grid:
        raise UserError("sweep: grid must name at least one planner setting")
    for name, values in grid.items():
        if not isinstance(values, list | tuple) or not values:
            raise UserError(
                f"sweep: grid.{name} must be a non-empty list of values, got {values!r}"
            )
    names = list(grid)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*grid.values())]


def point_name(point: Mapping[str, Any]) -> str:
    """The folder name of a grid point: `name=value,...`."""
    return ",".join(f"{name}={value}" for name, value in point.items())


def point_settings(base: EvalSettings, point: Mapping[str, Any], out_dir: Path) -> EvalSettings:
    """`base` with the point's values set on every planner, into `out_dir/<point>`."""
    overrides = {p: dict(base.overrides_for(p)) for p in base.planners}
    for planner in base.planners:
        overrides[planner].update(point)
    return dataclasses.replace(
        base,
        out_dir=str(out_dir / point_name(point)),
        planner_overrides=tuple(
            (p, tuple(sorted(kv.items()))) for p, kv in sorted(overrides.items())
        ),
    )


def check_sweep(base: EvalSettings, grid: Mapping[str, Sequence[Any]]) -> None:
    """Refuse, before anything runs, a point whose values a planner does not accept."""
    from cidjax.planning import make_planner

    if not base.planners:
        raise UserError("sweep: name the planners to sweep (planners: [...])")
    for point in grid_points(grid):
        for planner in base.planners:
            try:
                make_planner(planner, **{**base.overrides_for(planner), **point})
            except ValueError as error:
                raise UserError(
                    f"sweep: planner {planner} at {point_name(point)}: {error}"
                ) from None


def sweep(
    base: EvalSettings,
    grid: Mapping[str, Sequence[Any]],
    out_dir: Path | str,
    executor: ExecutorSpec | None = None,
    show_progress: bool = True,
    world_config: WorldConfig | None = None,
) -> dict[str, Any]:
    """Run every grid point (`grid_points`) of `base` (in `world_config`, default the
    shipped world) and write the sweep's table and plot into `out_dir`. Returns the
    content of `sweep.json`."""
    out = Path(out_dir)
    check_sweep(base, grid)
    points = grid_points(grid)
    rows = []
    for index, point in enumerate(points, start=1):
        if show_progress:
            print(f"sweep point {index}/{len(points)}: {point_name(point)}", flush=True)
        summary = evaluate(
            point_settings(base, point, out),
            world_config=world_config,
            show_progress=show_progress,
            executor=executor,
        )
        for planner in base.planners:
            stats = summary["planners"][planner]
            low, high = stats["collision_rate_ci"]
            rows.append(
                {
                    "point": point_name(point),
                    **{f"setting.{k}": v for k, v in point.items()},
                    "planner": planner,
                    "episodes": stats["episodes"],
                    "collisions": stats["collisions"],
                    "collision_rate": stats["collision_rate"],
                    "collision_rate_ci_low": low,
                    "collision_rate_ci_high": high,
                    "successes": stats["successes"],
                    "travel_time_mean_s": stats["travel_time_mean_s"],
                }
            )
    result = {
        "suite": base.suite,
        "seed": base.seed,
        "episodes_per_point": base.episodes,
        "planners": list(base.planners),
        "grid": {k: list(v) for k, v in grid.items()},
        "rows": rows,
    }
    atomic_write_json(out / "sweep.json", result)
    atomic_write_text(out / "sweep.csv", _csv(rows, list(grid)))
    atomic_write_bytes(out / "sweep.png", sweep_plot_png(result))
    return result


def _csv(rows: Sequence[Mapping[str, Any]], settings: Sequence[str]) -> str:
    header = ["point", *(f"setting.{s}" for s in settings), *COLUMNS[1:]]
    lines = [",".join(header)]
    for row in rows:
        lines.append(",".join("" if row[h] is None else str(row[h]) for h in header))
    return "\n".join(lines) + "\n"


def sweep_plot_png(result: Mapping[str, Any]) -> bytes:
    """Collision rate (with its 95 % interval) and travel time against the grid's first
    setting: one line per planner and combination of the other settings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    settings = list(result["grid"])
    x_name, others = settings[0], settings[1:]
    numeric = all(isinstance(v, int | float) for v in result["grid"][x_name])
    log_x = numeric and all(v > 0 for v in result["grid"][x_name])
    fig, (ax_c, ax_t) = plt.subplots(1, 2, figsize=(10, 4))
    lines: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in result["rows"]:
        key = (row["planner"], *(row[f"setting.{o}"] for o in others))
        lines.setdefault(key, []).append(row)
    for key, rows in lines.items():
        label = key[0] + "".join(f", {o}={v}" for o, v in zip(others, key[1:], strict=True))
        xs = [r[f"setting.{x_name}"] for r in rows] if numeric else list(range(len(rows)))
        rate = [r["collision_rate"] for r in rows]
        err = [
            [r["collision_rate"] - r["collision_rate_ci_low"] for r in rows],
            [r["collision_rate_ci_high"] - r["collision_rate"] for r in rows],
        ]
        ax_c.errorbar(xs, rate, yerr=err, marker="o", capsize=3, label=label)
        travel = [r["travel_time_mean_s"] for r in rows]
        ax_t.plot(xs, [t if t is not None else float("nan") for t in travel], marker="o")
    for ax, ylabel in ((ax_c, "collision rate (95 % CI)"), (ax_t, "travel time of successes (s)")):
        ax.set_xlabel(x_name)
        ax.set_ylabel(ylabel)
        if log_x:
            ax.set_xscale("log", base=2)
        elif not numeric:
            ax.set_xticks(range(len(result["grid"][x_name])), result["grid"][x_name])
        ax.grid(alpha=0.3)
    ax_c.legend(fontsize=8)
    fig.suptitle(
        f"{result['suite']} suite, seed {result['seed']}, "
        f"{result['episodes_per_point']} episodes per point"
    )
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()
