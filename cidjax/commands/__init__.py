"""Sub-commands of the `cidjax` CLI, one module each (see `cidjax.cli`)."""

from __future__ import annotations

import argparse
import contextlib
import textwrap
from collections.abc import Iterator, Sequence
from pathlib import Path

from cidjax.errors import UserError, UserFileNotFoundError

EXAMPLES_HEADER = "examples:"
"""The first line of every command's epilog; the lines after it that start with `cidjax`
are invocations (tests/test_entry_point.py parses each with the real parser)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """The help layout of `cidjax` and of every command: a description or epilog keeps
    its line breaks where a line is indented (examples) and is re-wrapped to the terminal
    elsewhere; an option's help ends with its default unless the help names it, the
    default is None or False (a flag) or the option is a positional argument."""

    def __init__(self, prog: str, **kwargs) -> None:
        kwargs.setdefault("max_help_position", 30)
        super().__init__(prog, **kwargs)

    def add_argument(self, action: argparse.Action) -> None:
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction):  # argparse counts 2 of their 4
            names = [len(self._format_action_invocation(a)) for a in action._get_subactions()]
            longest = self._current_indent + 4 + max(names, default=0)
            self._action_max_length = max(self._action_max_length, longest)

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        lines: list[str] = []
        paragraph: list[str] = []

        def flush() -> None:
            if paragraph:
                lines.extend(
                    textwrap.wrap(
                        " ".join(paragraph), width, initial_indent=indent, subsequent_indent=indent
                    )
                )
                paragraph.clear()

        for line in text.strip("\n").splitlines():
            if line.strip() and not line[0].isspace():
                paragraph.append(line.strip())
                continue
            flush()
            lines.append(indent + line.rstrip())
        flush()
        return "\n".join(lines)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = action.help or ""
        default = action.default
        if (
            action.option_strings
            and "default" not in help_text
            and default is not None
            and default is not False
            and default is not argparse.SUPPRESS
            and default != []
        ):
            help_text += " (default: %(default)s)"
        return help_text


def examples_epilog(*lines: str) -> str:
    """An epilog `examples:` of invocations (`cidjax ...`), each optionally after a
    comment line (`# ...`); argparse keeps its line breaks (`HelpFormatter`)."""
    return "\n".join([EXAMPLES_HEADER, *(f"  {line}" for line in lines)])


def add_command(
    subparsers: argparse._SubParsersAction,
    name: str,
    *,
    help: str,
    description: str,
    examples: tuple[str, ...],
) -> argparse.ArgumentParser:
    """The parser of command `name`: its one-line `help` (in `cidjax --help`), its
    `description` and an examples epilog, laid out by `HelpFormatter`."""
    return subparsers.add_parser(
        name,
        help=help,
        description=description,
        epilog=examples_epilog(*examples),
        formatter_class=HelpFormatter,
    )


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
