"""Sub-commands of the `cidjax` CLI, one module each (see `cidjax.cli`)."""

from collections.abc import Sequence
from pathlib import Path


def split_names(text: str) -> list[str]:
    """A comma-separated command-line list (`--planners a,b`) as names, blanks dropped."""
    return [name.strip() for name in text.split(",") if name.strip()]


def check_output_file(option: str, path: str | None, suffixes: Sequence[str]) -> None:
    """Refuse an output file option before any work: a wrong suffix or a missing folder
    (None, an option not given, passes)."""
    if path is None:
        return
    if Path(path).suffix.lower() not in suffixes:
        raise ValueError(f"{option} must end in {' or '.join(suffixes)}, got {path!r}")
    if not Path(path).resolve().parent.is_dir():
        raise FileNotFoundError(f"{option}: directory of {path!r} does not exist")
