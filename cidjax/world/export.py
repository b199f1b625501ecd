"""Host-side views of an `EpisodeRecord`: a one-line summary and a JSON export."""

from __future__ import annotations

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


def episode_summary(record: EpisodeRecord, label: str = "episode") -> str:
    """One line: outcome, travel time, collisions, executed lane changes."""
    record = _unbatched(record)
    alive = np.asarray(record.alive)
    steps = int(alive.sum()) - 1
    outcome = Outcome(int(record.outcome))
    time = f"{float(record.travel_time_s):.2f} s" if outcome != Outcome.RUNNING else "-"
    actions = np.asarray(record.ego_action)[:steps]
    executed = np.asarray(record.action_executed)[:steps]
    changes = int(np.sum((actions != Action.LANE_KEEP) & executed))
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
