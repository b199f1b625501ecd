"""The `cidjax` entry point itself: version, help, and the examples every command's
`--help` shows (each parses with the real parser; nothing runs, nothing compiles)."""

import argparse
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import cidjax
from cidjax.cli import build_parser, main
from cidjax.commands import EXAMPLES_HEADER

ROOT = Path(__file__).parents[1]
COMMANDS = (
    "classify-report",
    "evaluate",
    "pomdp-bench",
    "pool",
    "replay",
    "scenarios",
    "simulate",
    "train",
)


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"cidjax {cidjax.__version__}"
    assert main([]) == 0  # no command: the help, listing every command
    out = capsys.readouterr().out
    for command in COMMANDS:
        assert command in out


def subcommands() -> dict[str, argparse.ArgumentParser]:
    """Every command's parser, by name (discovered from cidjax/commands/, as the CLI does)."""
    parser = build_parser()
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(action.choices)


def invocations(text: str) -> list[str]:
    """The `cidjax ...` lines of a help text's epilog (comment lines `# ...` left out)."""
    return [line.strip() for line in text.splitlines() if line.strip().startswith("cidjax")]


def check_example(example: str, command: str | None) -> None:
    argv = shlex.split(example)[1:]
    args = build_parser().parse_args(argv)  # a bad flag or value exits with code 2
    assert args.command == command, example
    for token in argv:  # the shipped files an example names exist in a fresh clone
        if token.startswith(("configs/", "examples/")):
            assert (ROOT / token.split(":")[0]).is_file(), f"{example}: no file {token}"


def test_every_command_is_discovered():
    assert set(subcommands()) >= set(COMMANDS)


@pytest.mark.parametrize("name", sorted(subcommands()))
def test_help_has_examples_that_parse(name, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    parser = subcommands()[name]
    help_text = parser.format_help()
    assert parser.description and parser.description.split()[0] in help_text
    assert f"\n{EXAMPLES_HEADER}\n" in help_text, f"cidjax {name} --help has no examples"
    examples = invocations(help_text.split(f"\n{EXAMPLES_HEADER}\n", 1)[1])
    assert 1 <= len(examples) <= 4, examples
    assert examples == invocations(parser.epilog)  # argparse kept every line as written
    for example in examples:
        assert example.startswith(f"cidjax {name}"), example
        check_example(example, name)
    for action in parser._actions:  # every flag says what it is
        assert action.help, f"cidjax {name}: {action.option_strings or action.dest} has no help"


def test_main_help_lists_commands_one_line_each_and_starts_here(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    help_text = build_parser().format_help()
    lines = help_text.splitlines()
    for name in subcommands():
        (line,) = [line for line in lines if line.split()[:1] == [name]]
        assert len(line.split()) > 1, f"{name}: its help is not on the same line"
    start = help_text.split("\nstart here:\n", 1)[1]
    examples = invocations(start)
    assert examples == [
        "cidjax evaluate",
        "cidjax simulate --scenario scenario-1 --seed 0 --render out.gif",
    ]
    for example in examples:
        check_example(example, shlex.split(example)[1])
    assert help_text.rstrip().endswith(examples[-1])


def test_help_and_parsing_import_no_jax():
    """`cidjax --help` stays instant: building the parser and parsing every example
    imports no JAX (checked in a fresh interpreter; this one may have imported it)."""
    code = (
        "import sys, shlex\n"
        "from cidjax.cli import build_parser\n"
        "import test_entry_point as t\n"
        "for name, parser in t.subcommands().items():\n"
        "    for example in t.invocations(parser.epilog):\n"
        "        build_parser().parse_args(shlex.split(example)[1:])\n"
        "build_parser().format_help()\n"
        "assert 'jax' not in sys.modules, sorted(m for m in sys.modules if 'jax' in m)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), str(ROOT)])}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
