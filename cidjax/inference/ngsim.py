"""NGSIM vehicle trajectories -> the classifiers' windows (1 s by default) with intent labels.

Input: NGSIM trajectory files (US-101, I-80, Lankershim, Peachtree) as users download
them: the data.gov CSV export (any letter case in the header: `v_length`, all lower
case), the original headerless whitespace `.txt` (the 18 `NGSIM_COLUMNS`), or the
combined file with several `Location`s whose vehicle ids repeat (each location is
converted on its own). Only `REQUIRED_COLUMNS` are read; feet (or metres with
`units="m"`; a file whose lane spacing does not fit its unit is refused) and 10 Hz
frames (0.1 s). Conversion:

- axes: NGSIM `Local_Y` (along the road) is our `x`; NGSIM `Local_X` grows to the RIGHT,
  our `y` grows to the left, so `y = (X_ref - Local_X) * FEET` (`X_ref` = right edge of the
  rightmost lane; only differences of y enter the features);
- lanes: NGSIM `Lane_ID` 1 is the LEFTMOST lane, ours 0 is the rightmost, so a lane change
  to a smaller Lane_ID is LEFT_LANE_CHANGE. Lane centres are the median `Local_X` of the
  samples of each Lane_ID; the lane width is the median spacing of adjacent centres
  (or `lane_width`); `d_center = (centre - Local_X) * FEET`, clipped to [-w/2, w/2];
  a lane "exists" at `x` if it is observed (any vehicle) in a longitudinal range that
  contains `x` (so lane drops and on-ramps are respected). A Lane_ID flicker A -> B -> A
  shorter than `FLICKER_SECONDS` (a vehicle riding the line) is not two lane changes;
- time: each track is resampled at 0.25 s by linear interpolation of the positions
  (Lane_ID of the nearest frame).

Labels: a window whose last pose is within `lead_s` (default 1 s) BEFORE a Lane_ID change
(the crossing included) is LEFT/RIGHT; windows whose poses include the crossing or lie
within `lead_s` after it are dropped (ambiguous); every other window is LANE_KEEP.
NGSIM has no style labels (`style = -1`). Each window keeps its vehicle, location, Lane_ID
and Frame_ID.

Malformed input raises `UserError` naming the line and column: a missing column, a
non-numeric value, a repeated (Vehicle_ID, Frame_ID). A vehicle with a gap in its frames
is split at the gap (a documented skip, counted in `NgsimWindows.gaps`): no window
spans a gap.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

from cidjax.errors import UserError, UserFileNotFoundError
from cidjax.inference import features as feat
from cidjax.types import STEP_SECONDS, Intent

FEET = 0.3048
FRAME_SECONDS = 0.1
REQUIRED_COLUMNS = ("Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "Lane_ID")
"""The columns the loader reads; any others are ignored."""
NGSIM_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
    "Global_X",
    "Global_Y",
    "v_Length",
    "v_Width",
    "v_Class",
    "v_Vel",
    "v_Acc",
    "Lane_ID",
    "Preceding",
    "Following",
    "Space_Headway",
    "Time_Headway",
)
"""The 18 columns of the original headerless NGSIM `.txt` files, in their order."""
UNITS = {"ft": FEET, "m": 1.0}
"""Length units a file can be in, and their size in metres."""
FLICKER_SECONDS = 1.0
"""A lane excursion A -> B -> A shorter than this is a Lane_ID flicker, not two changes."""


@dataclasses.dataclass(frozen=True)
class NgsimWindows:
    """Windows of an NGSIM file.

    Attributes:
      windows: `f32[N, 4, 5]` intent features (style features: columns 0, 1, 4).
      intent: `int32[N]` labels (`Intent`); style: `int32[N]` all -1 (unknown).
      vehicle_id: `int32[N]`; location: `str[N]` the file's `Location` ("" without one);
        a track is a (location, vehicle_id) pair.
      t_end_s: `f32[N]` time of the last pose (s, the location's first frame = 0).
      frame_id: `int32[N]` the NGSIM Frame_ID nearest the last pose.
      lane_id: `int32[N]` the NGSIM Lane_ID at the last pose (1 = leftmost).
      lane_width: metres used for the clip of d_center (the first location's).
      gaps: number of frame gaps at which a track was split.
      flickers: number of Lane_ID flickers (A -> B -> A within `FLICKER_SECONDS`) removed.
    """

    windows: np.ndarray
    intent: np.ndarray
    style: np.ndarray
    vehicle_id: np.ndarray
    location: np.ndarray
    t_end_s: np.ndarray
    frame_id: np.ndarray
    lane_id: np.ndarray
    lane_width: float
    gaps: int
    flickers: int


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _rows(path: Path) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """(header, [(line number, cells)]) of a CSV with a header, a whitespace table with a
    header, or an original headerless NGSIM `.txt` (`NGSIM_COLUMNS`)."""
    if not path.is_file():
        raise UserFileNotFoundError(f"NGSIM file not found: {path}")
    with path.open(newline="") as f:
        lines = [(n, line) for n, line in enumerate(f, start=1) if line.strip()]
    if not lines:
        raise UserError(f"{path}: empty file (no header)")
    first = lines[0][1]
    comma = "," in first
    split = (lambda line: next(csv.reader([line]))) if comma else str.split
    cells = [c.strip() for c in split(first)]
    if all(_is_number(c) for c in cells):
        if len(cells) != len(NGSIM_COLUMNS):
            raise UserError(
                f"{path}:1: a file without a header must have the {len(NGSIM_COLUMNS)} "
                f"columns of the original NGSIM .txt ({', '.join(NGSIM_COLUMNS)}); "
                f"line 1 has {len(cells)} values"
            )
        header, body = list(NGSIM_COLUMNS), lines
    else:
        header, body = cells, lines[1:]
    return header, [(n, [c.strip() for c in split(line)]) for n, line in body]


def _read(path: Path) -> dict[str, np.ndarray]:
    """The used columns as float64 arrays, `Location` as str, and `line` (int64)."""
    header, rows = _rows(path)
    by_name = {h.lower(): i for i, h in enumerate(header)}
    missing = [c for c in REQUIRED_COLUMNS if c.lower() not in by_name]
    if missing:
        raise UserError(
            f"{path}: missing NGSIM column(s) {missing}; header is {header} "
            "(column names are matched without regard to case)"
        )
    index = {c: by_name[c.lower()] for c in REQUIRED_COLUMNS}
    location_col = by_name.get("location")
    values, locations, line_nos = [], [], []
    for line_no, row in rows:
        if len(row) != len(header):
            raise UserError(f"{path}:{line_no}: {len(row)} values, the header has {len(header)}")
        parsed = []
        for name, i in index.items():
            try:
                parsed.append(float(row[i]))
            except ValueError:
                raise UserError(
                    f"{path}:{line_no}: column {name} is not a number: {row[i]!r}"
                ) from None
        values.append(parsed)
        locations.append(row[location_col] if location_col is not None else "")
        line_nos.append(line_no)
    if not values:
        raise UserError(f"{path}: no data rows")
    data = np.asarray(values, np.float64)
    lines = np.asarray(line_nos, np.int64)
    if not np.all(np.isfinite(data)):
        bad = int(lines[np.argwhere(~np.isfinite(data))[0, 0]])
        raise UserError(f"{path}:{bad}: non-finite value")
    out: dict[str, np.ndarray] = dict(zip(index, data.T, strict=True))
    for name in ("Vehicle_ID", "Frame_ID", "Lane_ID"):
        bad_rows = np.flatnonzero(out[name] != np.round(out[name]))
        if bad_rows.size:
            raise UserError(
                f"{path}:{lines[bad_rows[0]]}: column {name} must hold integers, "
                f"got {out[name][bad_rows[0]]}"
            )
    bad_rows = np.flatnonzero(out["Lane_ID"] < 1)
    if bad_rows.size:
        raise UserError(
            f"{path}:{lines[bad_rows[0]]}: Lane_ID must be >= 1 (NGSIM lane 1 = leftmost), "
            f"got {int(out['Lane_ID'][bad_rows[0]])}"
        )
    out["Location"] = np.asarray(locations, dtype=object)
    out["line"] = lines
    return out


def remove_lane_flickers(lane: np.ndarray, max_frames: int) -> tuple[np.ndarray, int]:
    """`lane` (int[F], one track's Lane_ID per frame) with every excursion A -> B -> A of
    fewer than `max_frames` frames set back to A; returns it and the number removed."""
    lane = lane.copy()
    starts = np.flatnonzero(np.r_[True, lane[1:] != lane[:-1]])
    ends = np.r_[starts[1:], len(lane)]
    removed = 0
    for k in range(1, len(starts) - 1):
        s, e = starts[k], ends[k]
        if e - s < max_frames and lane[s - 1] == lane[e]:
            lane[s:e] = lane[s - 1]
            removed += 1
    return lane, removed


def load_ngsim(
    path: str | Path,
    *,
    lane_width: float | None = None,
    lead_s: float = 1.0,
    units: str = "ft",
    window_steps: int = feat.WINDOW_STEPS,
) -> NgsimWindows:
    """Read an NGSIM trajectory file and return its labelled windows (see module doc).

    `units`: the file's length unit, "ft" (NGSIM's) or "m"; a file whose lane spacing
    says otherwise is refused. `lane_width` (m) overrides the width derived from the
    lane centres. Each `Location` of a combined file is converted on its own.
    `window_steps`: feature steps of 0.25 s per window (the paper's 4 = 1 s).
    """
    path = Path(path)
    if lane_width is not None and not lane_width > 0:
        raise UserError(f"lane_width must be > 0 (m); got {lane_width}")
    if not lead_s > 0:
        raise UserError(f"lead_s must be > 0 (s); got {lead_s}")
    if units not in UNITS:
        raise UserError(f"units must be one of {sorted(UNITS)}; got {units!r}")
    if isinstance(window_steps, bool) or int(window_steps) != window_steps or window_steps < 1:
        raise UserError(f"window_steps must be an integer >= 1; got {window_steps!r}")
    d = _read(path)
    parts = [
        _location_windows(
            path, d, d["Location"] == loc, str(loc), lane_width, lead_s, units, window_steps
        )
        for loc in dict.fromkeys(d["Location"])
    ]
    parts = [p for p in parts if p is not None]
    if not parts:
        raise UserError(
            f"{path}: no track has {window_steps + 1} poses at 0.25 s "
            f"(>= {window_steps * STEP_SECONDS:g} s)"
        )

    def cat(name: str, dtype) -> np.ndarray:
        return np.concatenate([p[name] for p in parts]).astype(dtype)

    windows = cat("windows", np.float32)
    return NgsimWindows(
        windows=windows,
        intent=cat("intent", np.int32),
        style=np.full(len(windows), -1, np.int32),
        vehicle_id=cat("vehicle_id", np.int32),
        location=cat("location", object),
        t_end_s=cat("t_end_s", np.float32),
        frame_id=cat("frame_id", np.int32),
        lane_id=cat("lane_id", np.int32),
        lane_width=float(parts[0]["lane_width"]),
        gaps=int(sum(p["gaps"] for p in parts)),
        flickers=int(sum(p["flickers"] for p in parts)),
    )


def _location_windows(
    path: Path,
    d: dict[str, np.ndarray],
    rows: np.ndarray,
    location: str,
    lane_width: float | None,
    lead_s: float,
    units: str,
    window_steps: int,
) -> dict | None:
    """The windows of one `Location`'s rows (a dict of `NgsimWindows` fields), or None."""
    where = f"{path} (Location {location})" if location else str(path)
    vid = d["Vehicle_ID"][rows].astype(np.int64)
    frame = d["Frame_ID"][rows].astype(np.int64)
    lane = d["Lane_ID"][rows].astype(np.int64)
    lx, ly, line = d["Local_X"][rows], d["Local_Y"][rows], d["line"][rows]

    order = np.lexsort((frame, vid))
    vid, frame, lane, lx, ly, line = (a[order] for a in (vid, frame, lane, lx, ly, line))
    dup = np.flatnonzero((vid[1:] == vid[:-1]) & (frame[1:] == frame[:-1]))
    if dup.size:
        i = int(dup[0])
        raise UserError(
            f"{path}:{line[i + 1]}: Vehicle_ID {vid[i]} has Frame_ID {frame[i]} twice "
            f"(first on line {line[i]})" + (f" in Location {location}" if location else "")
        )

    scale = UNITS[units]
    lane_ids = np.unique(lane)
    centres = {int(k): float(np.median(lx[lane == k])) for k in lane_ids}
    extent = {int(k): (float(ly[lane == k].min()), float(ly[lane == k].max())) for k in lane_ids}
    c = np.asarray([centres[int(k)] for k in lane_ids])
    spacing = np.diff(c) / np.maximum(np.diff(lane_ids), 1)
    if spacing.size:
        _check_units(where, float(np.median(spacing)), units)
    if lane_width is None:
        lane_width = float(np.median(spacing)) * scale if spacing.size else 12.0 * FEET
        if not lane_width > 0:
            raise UserError(f"{where}: cannot derive a lane width from Local_X; pass lane_width")
    half = 0.5 * lane_width / scale
    x_ref = max(centres.values()) + half

    def exists(lane_id: np.ndarray, y: np.ndarray) -> np.ndarray:
        out = np.zeros(lane_id.shape, bool)
        for k, (lo, hi) in extent.items():
            out |= (lane_id == k) & (y >= lo) & (y <= hi)
        return out

    ratio = STEP_SECONDS / FRAME_SECONDS
    lead = int(round(lead_s / STEP_SECONDS))
    flicker_frames = int(round(FLICKER_SECONDS / FRAME_SECONDS))
    out: dict[str, list] = {
        k: [] for k in ("windows", "intent", "vehicle_id", "t_end_s", "frame_id", "lane_id")
    }
    gaps = flickers = 0
    starts = np.flatnonzero(np.r_[True, vid[1:] != vid[:-1]])
    ends = np.r_[starts[1:], len(vid)]
    for s, e in zip(starts, ends, strict=True):
        f = frame[s:e]
        breaks = np.flatnonzero(np.diff(f) != 1) + 1
        gaps += len(breaks)
        for seg in np.split(np.arange(s, e), breaks):
            if len(seg) < 2:
                continue
            fs = frame[seg]
            grid = np.arange(fs[0], fs[-1] + 1e-9, ratio)
            if len(grid) < window_steps + 1:
                continue
            seg_lane, removed = remove_lane_flickers(lane[seg], flicker_frames)
            flickers += removed
            gx = np.interp(grid, fs, lx[seg])
            gy = np.interp(grid, fs, ly[seg])
            near = np.clip(np.round(grid - fs[0]).astype(int), 0, len(seg) - 1)
            glane = seg_lane[near]
            centre = np.asarray([centres[int(k)] for k in glane])
            d_center = (centre - gx) * scale
            left = exists(glane - 1, gy)
            right = exists(glane + 1, gy)
            steps = feat.step_features(
                gy * scale, (x_ref - gx) * scale, left, right, d_center, lane_width
            )
            steps = np.asarray(steps)
            n = len(grid) - window_steps
            idx = np.arange(n)[:, None] + np.arange(window_steps)[None, :]
            windows = steps[idx]
            t_end = np.arange(n) + window_steps  # pose index of each window's end
            label = np.full(n, Intent.LANE_KEEP, np.int32)
            drop = np.zeros(n, bool)
            for c in np.flatnonzero(glane[1:] != glane[:-1]) + 1:  # first pose in new lane
                code = (
                    Intent.LEFT_LANE_CHANGE
                    if glane[c] < glane[c - 1]
                    else (Intent.RIGHT_LANE_CHANGE)
                )
                before = (t_end >= c - lead) & (t_end <= c)
                label[before & ~drop] = code
                spans = (t_end - window_steps < c) & (t_end > c)
                after = (t_end > c) & (t_end <= c + lead)
                drop |= spans | after
            keep = ~drop
            out["windows"].append(windows[keep])
            out["intent"].append(label[keep])
            out["vehicle_id"].append(np.full(int(keep.sum()), vid[s], np.int32))
            out["t_end_s"].append((grid[t_end[keep]] - frame.min()) * FRAME_SECONDS)
            out["frame_id"].append(fs[near[t_end[keep]]])
            out["lane_id"].append(glane[t_end[keep]])
    if not out["windows"]:
        return None
    merged = {k: np.concatenate(v) for k, v in out.items()}
    merged["location"] = np.full(len(merged["intent"]), location, dtype=object)
    return {**merged, "lane_width": lane_width, "gaps": gaps, "flickers": flickers}


def _check_units(where: str, spacing: float, units: str) -> None:
    """Refuse a file whose median lane spacing (in the file's units) does not fit `units`
    (NGSIM lanes are 12 ft = 3.7 m wide)."""
    if units == "ft" and spacing < 7.0:
        raise UserError(
            f"{where}: adjacent lane centres are {spacing:.2f} apart, too close for feet "
            "(NGSIM lanes are about 12 ft wide): the file looks like metres; load it with "
            "units='m' (cidjax classify --units m)"
        )
    if units == "m" and spacing > 7.0:
        raise UserError(
            f"{where}: adjacent lane centres are {spacing:.2f} apart, too far for metres "
            "(lanes are about 3.7 m wide): the file looks like feet; load it with units='ft'"
        )
