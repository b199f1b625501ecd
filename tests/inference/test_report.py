"""`cidjax train` + `cidjax classify-report` end to end on a tiny synthetic config."""

import json

import numpy as np
import pytest

from cidjax.cli import main
from cidjax.inference.report import _chains, windows_in_history


def test_classify_report_cli(tiny_run, tiny_config_file, tiny_cache, tmp_path, capsys):
    workdir, _ = tiny_run
    root = tmp_path
    out_json = root / "table.json"
    rc = main(
        [
            "classify-report",
            "--task",
            "style",
            "--config",
            str(tiny_config_file),
            "--weights",
            str(workdir),
            "--cache-dir",
            str(tiny_cache),
            "--json",
            str(out_json),
            "--out",
            str(root / "plots"),
            "--tsf-max-train",
            "200",
            "--tsf-trees",
            "10",
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    for name in ("Rule-based", "TSF", "LSTM network", "Bayes filter over 2 s (5 windows"):
        assert name in text
    assert "single 1 s window" in text
    result = json.loads(out_json.read_text())
    assert set(result["table"]) == {"lstm", "rule_based", "tsf"}
    for rep in result["table"].values():
        confusion = np.asarray(rep["confusion"])
        assert np.sum(confusion) == rep["n"] > 0
        assert rep["accuracy"] == pytest.approx(np.trace(confusion) / rep["n"])
    assert result["bayes_filter"][0]["n"] > 0
    for method in ("lstm", "rule_based", "tsf"):
        assert (root / "plots" / f"confusion_style_{method}.png").stat().st_size > 1000


def test_classify_report_wrong_task(tiny_config_file, capsys):
    rc = main(
        ["classify-report", "--task", "intent", "--config", str(tiny_config_file), "--no-tsf"]
    )
    assert rc == 2
    assert "is a 'style' config" in capsys.readouterr().err


def test_train_cli_bad_config(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("task: style\nlearning_rate: 1\n")
    assert main(["train", str(bad)]) == 2
    assert "unknown config key learning_rate" in capsys.readouterr().err


def test_chains_are_consecutive_windows_of_one_track():
    episode = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    vehicle = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1])
    t_end = np.array([4, 5, 6, 7, 8, 10, 4, 5, 6, 7, 8])
    chains = _chains(episode, vehicle, t_end, 5)
    assert chains.tolist() == [[0, 1, 2, 3, 4], [6, 7, 8, 9, 10]]


def test_train_cli_runs(tiny_config_file, tiny_cache, tmp_path, capsys):
    args = [
        "train",
        str(tiny_config_file),
        "--workdir",
        str(tmp_path / "run"),
        "--cache-dir",
        str(tiny_cache),
        "--export",
        str(tmp_path / "w" / "style.npz"),
    ]
    assert main(args) == 0
    assert "style LSTM test: accuracy" in capsys.readouterr().out
    assert (tmp_path / "w" / "style.npz").is_file()


def test_the_filter_history_holds_for_any_window():
    """2 s of history hold 5 windows of 1 s, 3 of 1.5 s and 1 of 2 s; a 3 s window,
    longer than the history, still counts as one."""
    assert [windows_in_history(2.0, w) for w in (4, 6, 8, 12)] == [5, 3, 1, 1]
    assert windows_in_history(4.0, 4) == 13 and windows_in_history(4.0, 8) == 9
