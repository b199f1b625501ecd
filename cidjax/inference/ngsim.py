"""NGSIM vehicle-trajectory CSV -> the classifiers' 1 s windows with intent labels.

Input: the public NGSIM schema (US-101, I-80 trajectory files) with at least the columns
`REQUIRED_COLUMNS`; feet and 10 Hz frames (0.1 s). Conversion:

- units: feet -> metres (`FEET = 0.3048`);
- axes: NGSIM `Local_Y` (along the road) is our `x`; NGSIM `Local_X` grows to the RIGHT,
  our `y` grows to the left, so `y = (X_ref - Local_X) * FEET` (`X_ref` = right edge of the
  rightmost lane; only differences of y enter the features);
- lanes: NGSIM `Lane_ID` 1 is the LEFTMOST lane, ours 0 is the rightmost, so a lane change
  to a smaller Lane_ID is LEFT_LANE_CHANGE. Lane centres are the median `Local_X` of the
  samples of each Lane_ID; the lane width is the median spacing of adjacent centres
  (or `lane_width`); `d_center = (centre - Local_X) * FEET`, clipped to [-w/2, w/2];
  a lane "exists" at `x` if it is observed (any vehicle) in a longitudinal range that
  contains `x` (so lane drops and on-ramps are respected);
- time: each track is resampled at 0.25 s by linear interpolation of the positions
  (Lane_ID of the nearest frame).

Labels: a window whose last pose is within `lead_s` (default 1 s) BEFORE a Lane_ID change
(the crossing included) is LEFT/RIGHT; windows whose poses include the crossing or lie
within `lead_s` after it are dropped (ambiguous); every other window is LANE_KEEP.
NGSIM has no style labels (`style = -1`).

Malformed input raises `ValueError` naming the line and column: a missing column, a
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
REQUIRED_COLUMNS = (
    "Vehicle_ID",
    "Frame_ID",
    "Total_Frames",
    "Global_Time",
    "Local_X",
    "Local_Y",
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


@dataclasses.dataclass(frozen=True)
class NgsimWindows:
    """Windows of an NGSIM file.

    Attributes:
      windows: `f32[N, 4, 5]` intent features (style features: columns 0, 1, 4).
      intent: `int32[N]` labels (`Intent`); style: `int32[N]` all -1 (unknown).
      vehicle_id: `int32[N]`; t_end_s: `f32[N]` time of the last pose (s, file frame 0 = 0).
      lane_width: metres used for the clip of d_center.
      gaps: number of frame gaps at which a track was split.
    """

    windows: np.ndarray
    intent: np.ndarray
    style: np.ndarray
    vehicle_id: np.ndarray
    t_end_s: np.ndarray
    lane_width: float
    gaps: int


def _read(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise UserFileNotFoundError(f"NGSIM file not found: {path}")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise UserError(f"{path}: empty file (no header)") from None
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise UserError(f"{path}: missing NGSIM column(s) {missing}; header is {header}")
        index = {
            c: header.index(c) for c in ("Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "Lane_ID")
        }
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(header):
                raise UserError(
                    f"{path}:{line_no}: {len(row)} values, the header has {len(header)}"
                )
            values = []
            for name, i in index.items():
                try:
                    values.append(float(row[i]))
                except ValueError:
                    raise UserError(
                        f"{path}:{line_no}: column {name} is not a number: {row[i]!r}"
                    ) from None
            rows.append(values)
    if not rows:
        raise UserError(f"{path}: no data rows")
    data = np.asarray(rows, np.float64)
    if not np.all(np.isfinite(data)):
        bad = int(np.argwhere(~np.isfinite(data))[0, 0]) + 2
        raise UserError(f"{path}:{bad}: non-finite value")
    out = dict(zip(index, data.T, strict=True))
    for name in ("Vehicle_ID", "Frame_ID", "Lane_ID"):
        if np.any(out[name] != np.round(out[name])):
            raise UserError(f"{path}: column {name} must hold integers")
    if np.any(out["Lane_ID"] < 1):
        raise UserError(f"{path}: Lane_ID must be >= 1 (NGSIM lane 1 = leftmost)")
    return out


def load_ngsim(
    path: str | Path, *, lane_width: float | None = None, lead_s: float = 1.0
) -> NgsimWindows:
    """Read an NGSIM trajectory CSV and return its labelled 1 s windows (see module doc)."""
    path = Path(path)
    if lane_width is not None and not lane_width > 0:
        raise UserError(f"lane_width must be > 0 (m); got {lane_width}")
    if not lead_s > 0:
        raise UserError(f"lead_s must be > 0 (s); got {lead_s}")
    d = _read(path)
    vid = d["Vehicle_ID"].astype(np.int64)
    frame = d["Frame_ID"].astype(np.int64)
    lane = d["Lane_ID"].astype(np.int64)
    lx, ly = d["Local_X"], d["Local_Y"]

    order = np.lexsort((frame, vid))
    vid, frame, lane, lx, ly = vid[order], frame[order], lane[order], lx[order], ly[order]
    dup = (vid[1:] == vid[:-1]) & (frame[1:] == frame[:-1])
    if np.any(dup):
        i = int(np.flatnonzero(dup)[0])
        raise UserError(f"{path}: Vehicle_ID {vid[i]} has Frame_ID {frame[i]} twice")

    lane_ids = np.unique(lane)
    centres = {int(k): float(np.median(lx[lane == k])) for k in lane_ids}
    extent = {int(k): (float(ly[lane == k].min()), float(ly[lane == k].max())) for k in lane_ids}
    if lane_width is None:
        c = np.asarray([centres[int(k)] for k in lane_ids])
        step = np.diff(c) / np.maximum(np.diff(lane_ids), 1)
        lane_width = float(np.median(step)) * FEET if step.size else 12.0 * FEET
        if not lane_width > 0:
            raise UserError(f"{path}: cannot derive a lane width from Local_X; pass lane_width")
    half_ft = 0.5 * lane_width / FEET
    x_ref = max(centres.values()) + half_ft

    def exists(lane_id: np.ndarray, y_ft: np.ndarray) -> np.ndarray:
        out = np.zeros(lane_id.shape, bool)
        for k, (lo, hi) in extent.items():
            out |= (lane_id == k) & (y_ft >= lo) & (y_ft <= hi)
        return out

    ratio = STEP_SECONDS / FRAME_SECONDS
    lead = int(round(lead_s / STEP_SECONDS))
    all_w, all_i, all_v, all_t = [], [], [], []
    gaps = 0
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
            if len(grid) < feat.POSE_HISTORY:
                continue
            gx = np.interp(grid, fs, lx[seg])
            gy = np.interp(grid, fs, ly[seg])
            near = np.clip(np.round(grid - fs[0]).astype(int), 0, len(seg) - 1)
            glane = lane[seg][near]
            centre = np.asarray([centres[int(k)] for k in glane])
            d_center = (centre - gx) * FEET
            left = exists(glane - 1, gy)
            right = exists(glane + 1, gy)
            steps = feat.step_features(
                gy * FEET, (x_ref - gx) * FEET, left, right, d_center, lane_width
            )
            steps = np.asarray(steps)
            n = len(grid) - feat.WINDOW_STEPS
            idx = np.arange(n)[:, None] + np.arange(feat.WINDOW_STEPS)[None, :]
            windows = steps[idx]
            t_end = np.arange(n) + feat.WINDOW_STEPS  # pose index of each window's end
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
                spans = (t_end - feat.WINDOW_STEPS < c) & (t_end > c)
                after = (t_end > c) & (t_end <= c + lead)
                drop |= spans | after
            keep = ~drop
            all_w.append(windows[keep])
            all_i.append(label[keep])
            all_v.append(np.full(int(keep.sum()), vid[s], np.int32))
            all_t.append((grid[t_end[keep]] - frame.min()) * FRAME_SECONDS)
    if not all_w:
        raise UserError(f"{path}: no track has {feat.POSE_HISTORY} poses at 0.25 s (>= 1 s)")
    windows = np.concatenate(all_w).astype(np.float32)
    return NgsimWindows(
        windows=windows,
        intent=np.concatenate(all_i).astype(np.int32),
        style=np.full(len(windows), -1, np.int32),
        vehicle_id=np.concatenate(all_v),
        t_end_s=np.concatenate(all_t).astype(np.float32),
        lane_width=float(lane_width),
        gaps=gaps,
    )
