"""Summary statistics of evaluation episodes: rates with Wilson intervals, means with t intervals.

Host-side (NumPy) code: it runs once per evaluation on the per-episode records, never
inside jit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

Z_95 = 1.959963984540054
"""Two-sided 95% quantile of the standard normal."""

OUTCOMES = ("success", "collision", "missed_destination", "timeout")
"""Outcome names an episode record may hold (see `cidjax.world.Outcome`)."""


def wilson_interval(successes: int, trials: int, z: float = Z_95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion; (0, 1) when `trials == 0`.

    Unlike the normal approximation it stays inside [0, 1] and is informative at
    0 or `trials` successes, which is where collision rates live.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # At 0 (or all) successes the bound is exactly 0 (or 1); the formula only rounds to it.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return (low, high)


def _t_quantile_975(dof: int) -> float:
    """0.975 quantile of Student's t with `dof` degrees of freedom (SciPy-free)."""
    table = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365,
             8: 2.306, 9: 2.262, 10: 2.228, 15: 2.131, 20: 2.086, 30: 2.042, 60: 2.000,
             120: 1.980}  # fmt: skip
    if dof in table:
        return table[dof]
    keys = sorted(table)
    if dof > keys[-1]:
        return Z_95
    lower = max(k for k in keys if k < dof)
    upper = min(k for k in keys if k > dof)
    # Interpolate linearly in 1/dof, which is how the quantile behaves.
    w = (1 / dof - 1 / upper) / (1 / lower - 1 / upper)
    return table[upper] + w * (table[lower] - table[upper])


def mean_interval(values: Sequence[float]) -> tuple[float | None, tuple[float, float] | None]:
    """Mean and 95% Student-t interval; `(None, None)` for no values, zero width for one."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        return None, None
    mean = float(x.mean())
    if x.size == 1:
        return mean, (mean, mean)
    half = _t_quantile_975(x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return mean, (mean - half, mean + half)


def summarize_planner(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Summary of one planner's episode records (dicts with `outcome`, `travel_time_s`,
    `decision_latency_ms`), with the keys of `summary.json`'s `planners.<name>`."""
    records = list(records)
    outcomes = [r["outcome"] for r in records]
    unknown = sorted(set(outcomes) - set(OUTCOMES))
    if unknown:
        raise ValueError(f"unknown outcome(s) {unknown}; allowed: {list(OUTCOMES)}")
    n = len(records)
    collisions = outcomes.count("collision")
    travel = [r["travel_time_s"] for r in records if r["outcome"] == "success"]
    travel_mean, travel_ci = mean_interval(travel)
    latencies = [r["decision_latency_ms"] for r in records]
    return {
        "episodes": n,
        "collisions": collisions,
        "collision_rate": collisions / n if n else None,
        "collision_rate_ci": list(wilson_interval(collisions, n)),
        "travel_time_mean_s": travel_mean,
        "travel_time_ci_s": list(travel_ci) if travel_ci else None,
        "successes": outcomes.count("success"),
        "timeouts": outcomes.count("timeout"),
        "missed_destination": outcomes.count("missed_destination"),
        "decision_latency_ms": float(np.mean(latencies)) if latencies else None,
    }


def summarize_by_scenario(
    records_by_planner: Mapping[str, Iterable[Mapping[str, Any]]],
) -> dict[str, dict[str, dict[str, Any]]]:
    """`scenario label -> planner -> summarize_planner` of that planner's episodes of the
    scenario (the records' `scenario`, e.g. `adversarial/scenario-1`): which scenarios a
    planner's collisions and slow episodes come from. Labels sorted, planners in order."""
    grouped: dict[str, dict[str, list[Mapping[str, Any]]]] = {}
    for planner, records in records_by_planner.items():
        for record in records:
            by_planner = grouped.setdefault(record["scenario"], {})
            by_planner.setdefault(planner, []).append(record)
    return {
        label: {
            planner: summarize_planner(grouped[label].get(planner, []))
            for planner in records_by_planner
        }
        for label in sorted(grouped)
    }
