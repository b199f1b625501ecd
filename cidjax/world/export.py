"""Host-side views of an `EpisodeRecord`: a one-line summary and a JSON export."""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any

import jax
import numpy as np

from cidjax.io import atomic_write_text
from cidjax.types import Action, Intent, Style
from cidjax.world.types import RECORD_ROWS, EpisodeRecord, Outcome


def _unbatched(record: EpisodeRecord) -> EpisodeRecord:
    record = jax.device_get(record)
    if np.ndim(record.x) != 2:
        raise ValueError(
            f"record must be unbatched (x: [T, V]), got x of shape {np.shape(record.x)}; "
            "index it first: jax.tree.map(lambda a: a[i], record)"
        )
    return record


def steps_run(record: EpisodeRecord) -> int:
    """Steps (decisions) the episode ran: row 0 and the row of every step that ran are
    alive (unbatched host record)."""
    return int(np.asarray(record.alive).sum()) - 1


def lane_changes(record: EpisodeRecord) -> int:
    """LEFT/RIGHT actions the road executed while the episode ran (unbatched host record)."""
    steps = steps_run(record)
    actions = np.asarray(record.ego_action)[:steps]
    executed = np.asarray(record.action_executed)[:steps]
    return int(np.sum((actions != Action.LANE_KEEP) & executed))


def trim_record(record: EpisodeRecord) -> EpisodeRecord:
    """An unbatched host record cut after its terminal row (the state the episode ended
    in, marked not alive), for animations and exports."""
    end = steps_run(record)
    rows: dict[str, Any] = {
        name: np.asarray(getattr(record, name))[: end + 1] for name in RECORD_ROWS
    }
    rows["alive"] = rows["alive"].copy()
    rows["alive"][-1] = int(record.outcome) == int(Outcome.RUNNING)
    info = jax.tree.map(lambda a: np.asarray(a)[: end + 1], record.info)
    return dataclasses.replace(record, **rows, info=info)


def episode_summary(record: EpisodeRecord, label: str = "episode") -> str:
    """One line: outcome, travel time, collisions, executed lane changes."""
    record = _unbatched(record)
    alive = np.asarray(record.alive)
    steps = steps_run(record)
    outcome = Outcome(int(record.outcome))
    time = f"{float(record.travel_time_s):.2f} s" if outcome != Outcome.RUNNING else "-"
    changes = lane_changes(record)
    exo_steps = int(np.sum(np.asarray(record.exo_collision) & alive))
    return (
        f"{label}: {outcome.name} | travel time {time} | steps {steps} | "
        f"ego collision {'yes' if bool(np.any(record.ego_collision)) else 'no'} | "
        f"exo-exo collision steps {exo_steps} | lane-change commands executed {changes}"
    )


def _json_array(a) -> Any:
    """An array as JSON-ready lists; floats rounded to 4 decimals."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        return np.round(a.astype(np.float64), 4).tolist()
    return a.tolist()


def record_to_dict(record: EpisodeRecord) -> dict[str, Any]:
    """A JSON-ready dict: road, per-step arrays (lists), labels by name, outcome."""
    record = _unbatched(record)
    road = {k: _json_array(getattr(record.road, k)) for k in record.road.__dataclass_fields__}
    return {
        "road": road,
        "length": _json_array(record.length),
        "width": _json_array(record.width),
        "steps": {name: _json_array(getattr(record, name)) for name in RECORD_ROWS},
        "outcome": Outcome(int(record.outcome)).name,
        "travel_time_s": float(record.travel_time_s),
        "labels": {
            "intent": [i.name for i in Intent],
            "style": [s.name for s in Style],
            "action": [a.name for a in Action],
        },
    }


def write_record_json(
    record: EpisodeRecord, path: str | os.PathLike, meta=None, arrays=None
) -> None:
    """Write `record_to_dict(record)` (plus `meta`, and each of `arrays` {name: array}
    under its name, converted like the record's arrays) to `path` atomically."""
    extra = {name: _json_array(a) for name, a in dict(arrays or {}).items()}
    data = {"meta": dict(meta or {}), **record_to_dict(record), **extra}
    atomic_write_text(path, json.dumps(data), make_parents=False)
