"""Write the README's table of record from the evaluation folders under `results/`.

The table sits in README.md between the markers `<!-- results:begin -->` and
`<!-- results:end -->` and is made only from `results/adversarial/summary.json` and
`results/normal/summary.json` (Tables II and III of the paper),
`results/normal-dense/summary.json` (dense normal traffic where caution costs time; its
timeouts are shown, since a planner stuck at a lane end is not counted in the travel
time) and `results/normal-queue/summary.json` (a queue beside the ego's free lane), each
written by `cidjax evaluate --config configs/evaluation/paper.yaml --suite
SUITE`, so that the README never shows a figure that the tracked results do not hold.

    python scripts/readme_results.py           # rewrite the table in README.md
    python scripts/readme_results.py --check   # exit 1 if README.md differs (a test runs this)
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cidjax.io import atomic_write_text

ROOT = Path(__file__).resolve().parent.parent
SUITES = ("adversarial", "normal", "normal-dense", "normal-queue")
WITH_TIMEOUTS = ("normal-dense",)
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
LABELS = {"cid-despot": "cid-despot (no IS)"}


def _summary(results: Path, suite: str) -> dict:
    path = results / suite / "summary.json"
    if not path.is_file():
        raise SystemExit(f"readme_results: {path} is missing; run the command in results/README.md")
    return json.loads(path.read_text())


def _travel(figures: dict) -> str:
    mean, ci = figures.get("travel_time_mean_s"), figures.get("travel_time_ci_s")
    if mean is None:
        return "-"
    return f"{mean:.1f}" if ci is None else f"{mean:.1f} [{ci[0]:.1f}, {ci[1]:.1f}]"


def results_table(results: Path) -> str:
    """The markdown block (without the markers) for the suites' summaries."""
    summaries = {suite: _summary(results, suite) for suite in SUITES}
    versions = {(s["cidjax_version"], s["source_sha256"][:12]) for s in summaries.values()}
    made_by = ", ".join(f"cidjax {v} (source {sha})" for v, sha in sorted(versions))
    order = summaries["adversarial"]["planner_order"]
    lines = [
        f"Made by **{made_by}**, seed {summaries['adversarial']['seed']}, "
        f"{summaries['adversarial']['episodes_per_planner']} episodes per planner and suite; "
        "collisions with their 95 % Wilson interval, mean travel time of the successful "
        "episodes with its 95 % t interval.",
        "",
        "| planner | "
        + " | ".join(
            f"{suite} collisions | {suite} travel s"
            + (f" | {suite} timeouts" if suite in WITH_TIMEOUTS else "")
            for suite in SUITES
        )
        + " |",
        "|---|" + "---:|" * (2 * len(SUITES) + len(WITH_TIMEOUTS)),
    ]
    for name in order:
        cells = [LABELS.get(name, name)]
        for suite in SUITES:
            figures = summaries[suite]["planners"].get(name)
            timeouts = suite in WITH_TIMEOUTS
            if figures is None:
                cells += ["-"] * (3 if timeouts else 2)
                continue
            lo, hi = figures["collision_rate_ci"]
            cells.append(f"{figures['collisions']} / {figures['episodes']} [{lo:.2f}, {hi:.2f}]")
            cells.append(_travel(figures))
            if timeouts:
                cells.append(str(figures["timeouts"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def updated_readme(readme: str, table: str) -> str:
    """`readme` with the text between the markers replaced by `table`."""
    if BEGIN not in readme or END not in readme:
        raise SystemExit(f"readme_results: README.md lacks the markers {BEGIN} and {END}")
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{table}\n{END}{tail}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if README.md differs")
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    args = parser.parse_args(argv)
    readme = args.readme.read_text()
    new = updated_readme(readme, results_table(args.results))
    if args.check:
        if new != readme:
            print(
                "readme_results: README.md's table differs from results/; run "
                "python scripts/readme_results.py",
                file=sys.stderr,
            )
            return 1
        return 0
    if new != readme:
        atomic_write_text(args.readme, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
