"""Classic POMDPs that validate the solver: Tiger, RockSample(n, k), Tag.

`get_problem(name)` maps the CLI names (tiger, rocksample-7-8, rocksample-11-11,
rocksample-15-15, tag, tag-shr) to `Problem`s ("tag": DESPOT's default mode-of-belief MDP
lower bound; "tag-shr": the per-scenario SHR rollout policy). `load_problem(spec)` also
takes a user's own `Problem` as `path/to/file.py:NAME` or `package.module:NAME`.
"""

from __future__ import annotations

from cidjax.despot.problems.problem import Problem
from cidjax.plugins import import_user_module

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


def load_problem(spec: str) -> Problem:
    """A built-in problem by name, or a user's `Problem` as `FILE.py:NAME` / `MODULE:NAME`.

    NAME is a `Problem`, or a function of no arguments that returns one. Errors name what
    is wrong (unknown name, missing file or module, no such attribute, not a Problem).
    """
    if ":" not in spec:
        if spec not in PROBLEM_NAMES:
            raise ValueError(
                f"problem must be one of {', '.join(PROBLEM_NAMES)}, or FILE.py:NAME / "
                f"MODULE:NAME for a Problem of your own; got {spec!r}"
            )
        return get_problem(spec)
    target, _, attr = spec.rpartition(":")
    if not target or not attr:
        raise ValueError(f"problem {spec!r}: expected FILE.py:NAME or MODULE:NAME")
    try:
        module = import_user_module(target)
    except (FileNotFoundError, ValueError) as error:
        raise type(error)(f"problem {spec!r}: {error}") from None
    if not hasattr(module, attr):
        found = ", ".join(sorted(k for k, v in vars(module).items() if isinstance(v, Problem)))
        raise ValueError(
            f"problem {spec!r}: {target} has no {attr!r} (its Problems: {found or 'none'})"
        )
    problem = getattr(module, attr)
    if callable(problem) and not isinstance(problem, Problem):
        problem = problem()
    if not isinstance(problem, Problem):
        raise ValueError(
            f"problem {spec!r}: {attr} is a {type(problem).__name__}, not a "
            "cidjax.despot.problems.Problem"
        )
    return problem


__all__ = ["PROBLEM_NAMES", "Problem", "get_problem", "load_problem"]
