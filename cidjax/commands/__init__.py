"""Sub-commands of the `cidjax` CLI, one module each (see `cidjax.cli`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path

from cidjax.errors import UserError, UserFileNotFoundError


def split_names(text: str) -> list[str]:
    """A comma-separated command-line list (`--planners a,b`) as names, blanks dropped."""
    return [name.strip() for name in text.split(",") if name.strip()]


@contextlib.contextmanager
def user_input() -> Iterator[None]:
    """Around a library call that only checks what the user gave (a name, a settings
    mapping, a folder): its ValueError / FileNotFoundError is raised again as a
    `UserError` (`UserFileNotFoundError`). Keep heavy work outside: there a ValueError
    is a bug."""
    try:
        yield
    except UserError:
        raise
    except FileNotFoundError as error:
        raise UserFileNotFoundError(str(error)) from error
    except ValueError as error:
        raise UserError(str(error)) from error


def check_output_file(option: str, path: str | None, suffixes: Sequence[str]) -> None:
    """Refuse an output file option before any work: a wrong suffix or a missing folder
    (None, an option not given, passes)."""
    if path is None:
        return
    if Path(path).suffix.lower() not in suffixes:
        raise UserError(f"{option} must end in {' or '.join(suffixes)}, got {path!r}")
    if not Path(path).resolve().parent.is_dir():
        raise UserFileNotFoundError(f"{option}: directory of {path!r} does not exist")
    if Path(path).is_dir():
        raise UserError(f"{option} {path!r} is a folder; name a file")


def check_output_dir(option: str, path: str | Path) -> None:
    """Refuse an output folder option that names an existing file."""
    if Path(path).exists() and not Path(path).is_dir():
        raise UserError(f"{option} {str(path)!r} exists and is not a folder")
