"""The end products of an evaluation: `summary.json`, `table.md`, `table.csv` and the
collision-rate against travel-time plot. Host-side; every file is written atomically."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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


def tradeoff_plot_png(planners: Mapping[str, Mapping[str, Any]], title: str = "") -> bytes:
    """Collision rate (with its Wilson interval) against mean travel time, one point per
    planner: the safety/efficiency trade-off the paper argues. Returns PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    for name, s in planners.items():
        if s["travel_time_mean_s"] is None:
            continue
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
                    xytext=(5, 5), fontsize=8)  # fmt: skip
    ax.set_xlabel("mean travel time of successful episodes (s)")
    ax.set_ylabel("collision rate (95% Wilson interval)")
    ax.set_ylim(bottom=-0.02)
    ax.grid(alpha=0.3)
    ax.set_title(title or "safety vs efficiency")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    else:
        ax.text(0.5, 0.5, "no successful episode yet", ha="center", transform=ax.transAxes)
    buffer = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    return buffer.getvalue()


def write_report(
    out_dir: Path | str,
    planners: Mapping[str, Mapping[str, Any]],
    meta: Mapping[str, Any],
    planner_order: Sequence[str] | None = None,
    title: str | None = None,
) -> dict[str, Path]:
    """Write summary.json, table.md, table.csv and tradeoff.png into `out_dir` (titled
    `title`, by default the suite and seed of `meta`)."""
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
    atomic_write_json(paths["summary"], {**meta, "planners": planners})
    atomic_write_text(paths["table_md"], markdown_table(planners, title))
    atomic_write_text(paths["table_csv"], csv_table(planners))
    atomic_write_bytes(paths["plot"], tradeoff_plot_png(planners, title))
    return paths
