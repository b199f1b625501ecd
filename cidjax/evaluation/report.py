"""The end products of an evaluation: `summary.json`, `table.md`, `table.csv` and the
collision-rate against travel-time plot. Host-side; every file is written atomically."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cidjax.io import atomic_write_bytes, atomic_write_json, atomic_write_text

TABLE_COLUMNS = (
    ("planner", "Planner"),
    ("episodes", "Episodes"),
    ("collision_rate", "Collision rate"),
    ("collision_rate_ci", "95% CI"),
    ("travel_time_mean_s", "Travel time (s)"),
    ("travel_time_ci_s", "95% CI (s)"),
    ("successes", "Successes"),
    ("missed_destination", "Missed dest."),
    ("timeouts", "Timeouts"),
    ("decision_latency_ms", "Latency (ms)"),
)


def _cell(key: str, value: Any) -> str:
    if value is None:
        return "-"
    if key == "collision_rate":
        return f"{value:.2f}"
    if key == "collision_rate_ci":
        return f"[{value[0]:.2f}, {value[1]:.2f}]"
    if key == "travel_time_ci_s":
        return f"[{value[0]:.1f}, {value[1]:.1f}]"
    if key in ("travel_time_mean_s",):
        return f"{value:.1f}"
    if key == "decision_latency_ms":
        return f"{value:.1f}"
    return str(value)


def table_rows(planners: Mapping[str, Mapping[str, Any]]) -> list[list[str]]:
    """One row of formatted cells per planner, in the given order."""
    rows = []
    for name, stats in planners.items():
        row = {"planner": name, **stats}
        rows.append([_cell(key, row.get(key)) for key, _ in TABLE_COLUMNS])
    return rows


def markdown_table(planners: Mapping[str, Mapping[str, Any]], title: str = "") -> str:
    """The paper's Table II/III as Markdown, with the extra columns cidjax reports."""
    header = [label for _, label in TABLE_COLUMNS]
    lines = [f"**{title}**", ""] if title else []
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(planners)]
    return "\n".join(lines) + "\n"


def csv_table(planners: Mapping[str, Mapping[str, Any]]) -> str:
    """Unformatted numbers, one row per planner (intervals as two columns)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(
        ["planner", "episodes", "collision_rate", "collision_rate_ci_low",
         "collision_rate_ci_high", "travel_time_mean_s", "travel_time_ci_low_s",
         "travel_time_ci_high_s", "successes", "missed_destination", "timeouts",
         "decision_latency_ms"]
    )  # fmt: skip
    for name, s in planners.items():
        ci = s["collision_rate_ci"]
        tci = s["travel_time_ci_s"] or [None, None]
        writer.writerow(
            [name, s["episodes"], s["collision_rate"], ci[0], ci[1], s["travel_time_mean_s"],
             tci[0], tci[1], s["successes"], s["missed_destination"], s["timeouts"],
             s["decision_latency_ms"]]
        )  # fmt: skip
    return buffer.getvalue()


def _pyplot():
    """matplotlib's pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    """The figure as PNG bytes; the figure is closed."""
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png")
    _pyplot().close(fig)
    return buffer.getvalue()


def scenario_label(label: str) -> str:
    """`adversarial/scenario-1` -> `scenario-1`: the suite is in the title already."""
    return label.rsplit("/", 1)[-1]


def scenario_markdown_table(
    per_scenario: Mapping[str, Mapping[str, Mapping[str, Any]]], title: str = ""
) -> str:
    """One row per planner, one column per scenario: `collisions/episodes, mean travel time
    of the successful episodes (s)` (`-` where none succeeded)."""
    labels = list(per_scenario)
    planners = list(per_scenario[labels[0]]) if labels else []
    lines = [f"**{title}**", ""] if title else []
    lines.append("Collisions / episodes, mean travel time of the successful episodes (s).")
    lines.append("")
    lines.append("| Planner | " + " | ".join(scenario_label(x) for x in labels) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * len(labels)) + "|")
    for name in planners:
        cells = []
        for label in labels:
            s = per_scenario[label][name]
            travel = _cell("travel_time_mean_s", s["travel_time_mean_s"])
            cells.append(f"{s['collisions']}/{s['episodes']}, {travel}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def scenario_plot_png(
    per_scenario: Mapping[str, Mapping[str, Mapping[str, Any]]], title: str = ""
) -> bytes:
    """Collision rate and mean travel time per scenario, grouped bars of the planners: where
    each planner collides and where it is slow. Returns PNG bytes."""
    plt = _pyplot()
    labels = list(per_scenario)
    planners = list(per_scenario[labels[0]]) if labels else []
    x = np.arange(len(labels))
    width = 0.8 / max(len(planners), 1)
    fig, (ax_rate, ax_time) = plt.subplots(1, 2, figsize=(11.0, 4.2), dpi=110)
    for i, name in enumerate(planners):
        stats = [per_scenario[label][name] for label in labels]
        rates = [s["collision_rate"] or 0.0 for s in stats]
        times = [s["travel_time_mean_s"] or 0.0 for s in stats]
        offset = x - 0.4 + width * (i + 0.5)
        ax_rate.bar(offset, rates, width, label=name)
        ax_time.bar(offset, times, width, label=name)
    for ax, ylabel in (
        (ax_rate, "collision rate"),
        (ax_time, "mean travel time of successful episodes (s)"),
    ):
        ax.set_xticks(x, [scenario_label(label) for label in labels])
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    ax_rate.set_ylim(0.0, 1.0)
    ax_time.legend(fontsize=7, loc="best")
    fig.suptitle(f"{title}: per scenario" if title else "per scenario")
    return _png(fig)


def _label_offsets(points: Sequence[tuple[float, float]], step_pt: float = 10.0) -> list[float]:
    """Vertical offsets (points) for the labels of `points` (x, y in data units) so that
    labels of nearby points stack instead of printing over each other: a label moves up
    one `step_pt` while an earlier label sits at the same height within 12 % of the x
    span and 6 % of the y span."""
    if not points:
        return []
    xs, ys = zip(*points, strict=True)
    x_span = max(max(xs) - min(xs), 1e-9)
    y_span = max(max(ys) - min(ys), 0.05)
    placed: list[tuple[float, float, float]] = []
    offsets = []
    for x, y in points:
        dy = 5.0
        while any(
            abs(x - px) < 0.12 * x_span and abs(y - py) < 0.06 * y_span and pdy == dy
            for px, py, pdy in placed
        ):
            dy += step_pt
        placed.append((x, y, dy))
        offsets.append(dy)
    return offsets


def tradeoff_plot_png(planners: Mapping[str, Mapping[str, Any]], title: str = "") -> bytes:
    """Collision rate (with its Wilson interval) against mean travel time, one point per
    planner: the safety/efficiency trade-off the paper argues. Returns PNG bytes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    shown = {n: s for n, s in planners.items() if s["travel_time_mean_s"] is not None}
    label_dy = _label_offsets(
        [(s["travel_time_mean_s"], s["collision_rate"]) for s in shown.values()]
    )
    for (name, s), dy in zip(shown.items(), label_dy, strict=True):
        rate = s["collision_rate"]
        low, high = s["collision_rate_ci"]
        t_low, t_high = s["travel_time_ci_s"]
        ax.errorbar(
            s["travel_time_mean_s"],
            rate,
            yerr=[[max(rate - low, 0.0)], [max(high - rate, 0.0)]],
            xerr=[
                [max(s["travel_time_mean_s"] - t_low, 0.0)],
                [max(t_high - s["travel_time_mean_s"], 0.0)],
            ],  # fmt: skip
            fmt="o",
            capsize=3,
            label=name,
        )
        ax.annotate(name, (s["travel_time_mean_s"], rate), textcoords="offset points",
                    xytext=(5, dy), fontsize=8)  # fmt: skip
    ax.set_xlabel("mean travel time of successful episodes (s)")
    ax.set_ylabel("collision rate (95% Wilson interval)")
    ax.set_ylim(bottom=-0.02)
    ax.grid(alpha=0.3)
    ax.set_title(title or "safety vs efficiency")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    else:
        ax.text(0.5, 0.5, "no successful episode yet", ha="center", transform=ax.transAxes)
    return _png(fig)


def report_markdown(
    planners: Mapping[str, Mapping[str, Any]],
    title: str = "",
    per_scenario: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> str:
    """What `table.md` holds and the commands print: the table, then the per-scenario one
    when `per_scenario` is given."""
    text = markdown_table(planners, title)
    if per_scenario:
        text += "\n" + scenario_markdown_table(per_scenario, "Per scenario")
    return text


def write_report(
    out_dir: Path | str,
    planners: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    planner_order: Sequence[str] | None = None,
    title: str | None = None,
    per_scenario: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> dict[str, Path]:
    """Write summary.json, table.md, table.csv and tradeoff.png into `out_dir` (titled
    `title`, by default the suite and seed of `meta`). With `per_scenario`
    (`metrics.summarize_by_scenario`), summary.json holds it too, table.md adds the
    per-scenario table and scenarios.png plots it."""
    out_dir = Path(out_dir)
    order = list(planner_order) if planner_order else list(planners)
    planners = {name: planners[name] for name in order}
    title = title or f"{meta.get('suite', '')} suite, seed {meta.get('seed', '')}"
    paths = {
        "summary": out_dir / "summary.json",
        "table_md": out_dir / "table.md",
        "table_csv": out_dir / "table.csv",
        "plot": out_dir / "tradeoff.png",
    }
    extra: dict[str, Any] = {}
    if per_scenario:
        per_scenario = {
            label: {name: by_planner[name] for name in order}
            for label, by_planner in per_scenario.items()
        }
        extra["per_scenario"] = per_scenario
        paths["scenario_plot"] = out_dir / "scenarios.png"
        atomic_write_bytes(paths["scenario_plot"], scenario_plot_png(per_scenario, title))
    atomic_write_json(paths["summary"], {**meta, "planners": planners, **extra})
    atomic_write_text(paths["table_md"], report_markdown(planners, title, per_scenario))
    atomic_write_text(paths["table_csv"], csv_table(planners))
    atomic_write_bytes(paths["plot"], tradeoff_plot_png(planners, title))
    return paths
