"""The output folder of an evaluation: a run fingerprint, episode lines, and atomic writes.

Layout of `DIR`:

- `run.json`: the configuration that produced the results (suite, seed, planners' settings,
  episodes, package version). A later run into the same folder must have the same
  configuration except for the episode count and planner list, or it is refused,
  so results of different configurations are never mixed.
- `world.yaml`: the world config the episodes ran in (a `cidjax.world` config file), so
  that `cidjax replay` rebuilds the run's world without being told. Folders written
  before it existed ran in the shipped default world.
- `episodes.jsonl`: one JSON object per finished episode, appended and flushed as each
  batch finishes, so an interrupted run loses at most the batch in flight and resumes
  where it stopped.
- `summary.json`, `table.md`, `table.csv`, plots and GIFs: written at the end, each through
  a temporary file and a rename.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from cidjax.errors import UserError
from cidjax.io import atomic_write_json, atomic_write_text

RUN_FILE = "run.json"
EPISODES_FILE = "episodes.jsonl"
WORLD_FILE = "world.yaml"

RESUMABLE_KEYS = ("episodes", "planners")
"""Fingerprint keys that may differ between runs into one folder (more episodes, more
planners extend a run; everything else must match)."""
PLANNER_SETTINGS_KEY = "planner_settings"
"""Fingerprint key of `{planner: settings}`; planners may be added, shared ones must agree."""
MEASURED_KEYS = ("decision_latency_ms", "batch_size")
"""Record fields that are measurements or run settings, not results: they may differ
between two runs of the same episode (in a pool, or a replay)."""


class EpisodeStore:
    """Append-only store of episode records in `DIR/episodes.jsonl`, keyed by
    `(planner, episode)`, with the run fingerprint check of `DIR/run.json`."""

    def __init__(self, out_dir: Path | str, fingerprint: Mapping[str, Any]):
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise UserError(f"--out {self.out_dir} exists and is not a folder")
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self._check_fingerprint(dict(fingerprint))
        self.records: dict[tuple[str, int], dict[str, Any]] = {}
        self._load()

    @property
    def episodes_path(self) -> Path:
        return self.out_dir / EPISODES_FILE

    def _check_fingerprint(self, fingerprint: dict[str, Any]) -> None:
        run_path = self.out_dir / RUN_FILE
        if run_path.exists():
            previous = json.loads(run_path.read_text())
            check_same_configuration(
                previous, fingerprint, RESUMABLE_KEYS, f"output folder {self.out_dir}"
            )
            merged = dict(previous)
            merged["episodes"] = max(previous.get("episodes", 0), fingerprint["episodes"])
            merged["planners"] = sorted(
                set(previous.get("planners", [])) | set(fingerprint["planners"])
            )
            merged[PLANNER_SETTINGS_KEY] = {
                **previous.get(PLANNER_SETTINGS_KEY, {}),
                **fingerprint.get(PLANNER_SETTINGS_KEY, {}),
            }
            fingerprint = merged
        elif self.episodes_path.exists():
            raise UserError(
                f"output folder {self.out_dir} has {EPISODES_FILE} but no {RUN_FILE}; "
                "refusing to mix results of an unknown configuration"
            )
        atomic_write_json(run_path, fingerprint)

    def _load(self) -> None:
        if not self.episodes_path.exists():
            return
        self.records = read_episode_records(self.episodes_path)
        # Rewrite without a cut last line so that appends start on a clean line.
        atomic_write_text(
            self.episodes_path,
            "".join(json.dumps(r, sort_keys=True) + "\n" for r in self.records.values()),
        )

    def done(self, planner: str, episode: int) -> bool:
        """Whether the episode already has a record."""
        return (planner, int(episode)) in self.records

    def append(self, records: Iterable[Mapping[str, Any]]) -> None:
        """Append finished episodes and flush them to disk before returning."""
        records = [dict(r) for r in records]
        with open(self.episodes_path, "a", encoding="utf-8") as handle:
            for record in records:
                handle.write(json.dumps(record, sort_keys=True) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
        for record in records:
            self.records[(record["planner"], int(record["episode"]))] = record

    def planner_records(self, planner: str, episodes: int) -> list[dict[str, Any]]:
        """Records of `planner` for episodes `0 .. episodes-1`, in episode order."""
        return [self.records[(planner, e)] for e in range(episodes) if (planner, e) in self.records]


def check_same_configuration(
    before: Mapping[str, Any],
    now: Mapping[str, Any],
    free_keys: Iterable[str],
    where: str,
    hint: str = "use another --out or delete it",
) -> None:
    """Raise UserError unless two run fingerprints agree on every key outside
    `free_keys`, and on the settings of every planner both hold (`where` names the
    results in the message, `hint` ends it)."""
    free = set(free_keys)
    fixed_now = {k: v for k, v in now.items() if k not in free}
    fixed_before = {k: v for k, v in before.items() if k not in free}
    now_settings = fixed_now.pop(PLANNER_SETTINGS_KEY, {})
    before_settings = fixed_before.pop(PLANNER_SETTINGS_KEY, {})
    changed = sorted(
        p for p in set(now_settings) & set(before_settings) if now_settings[p] != before_settings[p]
    )
    if changed:
        raise UserError(
            f"{where} holds results of other settings of planner(s) {', '.join(changed)}; {hint}"
        )
    if fixed_now != fixed_before:
        differing = sorted(
            k for k in set(fixed_now) | set(fixed_before) if fixed_now.get(k) != fixed_before.get(k)
        )
        raise UserError(
            f"{where} holds results of a different configuration "
            f"(differs in: {', '.join(differing)}); {hint}"
        )


def read_episode_records(path: Path | str) -> dict[tuple[str, int], dict[str, Any]]:
    """The records of an `episodes.jsonl`, keyed by `(planner, episode)`. A cut last line
    (an interrupted write: not JSON and no newline after it) is skipped; any other line
    that is not a JSON episode record is a `UserError` naming the line."""
    path = Path(path)
    records: dict[tuple[str, int], dict[str, Any]] = {}
    text = path.read_text()
    lines = text.splitlines()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines) and not text.endswith("\n"):
                continue  # a line cut by an interruption: that episode is simply rerun
            raise UserError(
                f"{path}:{number} is not valid JSON; delete that line (its episode is rerun) "
                "or use another --out"
            ) from None
        try:
            records[(record["planner"], int(record["episode"]))] = record
        except (TypeError, KeyError, ValueError):
            raise UserError(
                f"{path}:{number} is not an episode record (no planner and episode); delete "
                "that line (its episode is rerun) or use another --out"
            ) from None
    return records


def episode_result(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record without its `MEASURED_KEYS`: what two runs of one episode must share."""
    return {k: v for k, v in record.items() if k not in MEASURED_KEYS}
