"""The `cidjax` entry point itself: version, help."""

import pytest

import cidjax
from cidjax.cli import main


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"cidjax {cidjax.__version__}"
    assert main([]) == 0  # no command: the help, listing every command
    out = capsys.readouterr().out
    for command in ("evaluate", "pomdp-bench", "pool", "replay", "scenarios", "simulate", "train"):
        assert command in out
