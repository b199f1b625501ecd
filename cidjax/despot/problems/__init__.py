"""Classic POMDPs that validate the solver: Tiger, RockSample(n, k), Tag.

`get_problem(name)` maps the CLI names (tiger, rocksample-7-8, rocksample-11-11,
rocksample-15-15, tag, tag-shr) to `Problem`s ("tag": DESPOT's default mode-of-belief MDP
lower bound; "tag-shr": the per-scenario SHR rollout policy).
"""

from __future__ import annotations

from cidjax.despot.problems.problem import Problem

PROBLEM_NAMES = (
    "tiger",
    "rocksample-7-8",
    "rocksample-11-11",
    "rocksample-15-15",
    "tag",
    "tag-shr",
)


def get_problem(name: str) -> Problem:
    """The `Problem` called `name` (one of PROBLEM_NAMES); ValueError otherwise."""
    if name == "tiger":
        from cidjax.despot.problems.tiger import tiger

        return tiger()
    if name.startswith("rocksample-") and name in PROBLEM_NAMES:
        from cidjax.despot.problems.rocksample import rocksample

        n, k = (int(x) for x in name.split("-")[1:])
        return rocksample(n, k)
    if name in ("tag", "tag-shr"):
        from cidjax.despot.problems.tag import tag

        return tag(default="mode-mdp" if name == "tag" else "shr")
    raise ValueError(f"problem must be one of {', '.join(PROBLEM_NAMES)}; got {name!r}")


__all__ = ["PROBLEM_NAMES", "Problem", "get_problem"]
