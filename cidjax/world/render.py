"""Pictures of one episode: an animated GIF and a strip of frames like the paper's Fig. 1.

Host-side only (numpy, matplotlib's Agg canvas, Pillow's GIF writer): nothing here is
traced or jitted, and no core module imports this one. It reads an unbatched
`cidjax.world.EpisodeRecord` (index a batch first, e.g. `jax.tree.map(lambda a: a[i], rec)`).

What a frame shows, in a window that follows the ego along the road:

- the lanes where they exist (lanes that begin or end are drawn only over their extent),
  dashed markings between two existing lanes, solid edges elsewhere, the goal line and
  the destination lane;
- the ego in cyan; every exo-vehicle in the colour / pattern of its ground-truth style
  (`STYLE_FACE`, `STYLE_HATCH`: normal violet, longitudinally erratic yellow with black
  stripes across, laterally erratic white with black stripes along, both erratic orange
  with a black cross-hatch), its speed in m/s written behind it;
- the ego action applied from this step as the colour of a strip over the lane it leads
  to (`ACTION_COLOR`: keep blue, left green, right red; faint and labelled when the road
  context did not let it execute);
- time, ego speed and action in the header, the outcome on the last frame;
- optionally (`RenderAnnotations`) the inferred beliefs of each exo-vehicle as two small
  stacked bars above it: intent (keep / left / right in the action colours) and style
  (in the style colours).

Vehicle poses are taken as the centre of the rectangle (x, y), heading in radians.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from cidjax.io import atomic_path
from cidjax.road import lane_index
from cidjax.types import NUM_INTENTS, NUM_STYLES, STEP_SECONDS, Action, Style
from cidjax.world.types import Outcome

EGO_COLOR = "#00ffff"
"""Ego face colour (cyan, as in the paper)."""

STYLE_FACE = {
    Style.NORMAL: "#8a2be2",
    Style.LONGITUDINALLY_ERRATIC: "#ffd400",
    Style.LATERALLY_ERRATIC: "#ffffff",
    Style.BOTH_ERRATIC: "#ff8c00",
}
"""Face colour of an exo-vehicle by ground-truth style."""

STYLE_HATCH = {
    Style.NORMAL: "",
    Style.LONGITUDINALLY_ERRATIC: "||",
    Style.LATERALLY_ERRATIC: "--",
    Style.BOTH_ERRATIC: "++",
}
"""Black stripe pattern by style: across the car (braking), along it (steering), both."""

ACTION_COLOR = {
    Action.LANE_KEEP: "#1f5fff",
    Action.LEFT_LANE_CHANGE: "#00c040",
    Action.RIGHT_LANE_CHANGE: "#ff2020",
}
"""Colour of the ego's lane strip by applied action (paper: blue, green, red)."""

STRIP_ALPHA = 0.45
"""Opacity of the action strip over the asphalt (a quarter of that when not executed)."""

ASPHALT_COLOR = "#5c5c5c"
OFFROAD_COLOR = "#d9e6cc"
GOAL_COLOR = "#ffffff"

_STYLE_SHORT = {
    Style.NORMAL: "normal",
    Style.LONGITUDINALLY_ERRATIC: "lon. erratic",
    Style.LATERALLY_ERRATIC: "lat. erratic",
    Style.BOTH_ERRATIC: "both erratic",
}
_HEADER_PX = 26
_LEGEND_PX = 24
_BAR_HEIGHT_M = 0.4
_BAR_GAP_M = 0.1


@dataclasses.dataclass(frozen=True)
class RenderAnnotations:
    """Optional per-step overlays, e.g. the planner's inferred beliefs (host numpy arrays).

    Attributes:
      intent_probs: f32[T, V, 3] P(lane keep, left, right) per step and vehicle, or None.
      style_probs: f32[T, V, 4] P(normal, lon., lat., both erratic), or None.
      title: text written at the right of every frame's header (e.g. the planner's name).

    `T`, `V` are those of the record. Row 0 (the ego) is ignored. A vehicle whose row
    holds a NaN at step t gets no bar at t (no belief yet).
    """

    intent_probs: Any = None
    style_probs: Any = None
    title: str | None = None


@dataclasses.dataclass(frozen=True)
class _Episode:
    """The record's arrays as host numpy, validated, plus derived per-step values."""

    num_lanes: int
    lane_width: float
    length: float
    lane_start: np.ndarray  # f32[L] m
    lane_end: np.ndarray  # f32[L] m
    goal_x: float
    dest_lane: int
    time_s: np.ndarray  # f32[T]
    x: np.ndarray  # f32[T, V]
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    vlength: np.ndarray  # f32[V]
    vwidth: np.ndarray
    valid: np.ndarray  # bool[T, V]
    style: np.ndarray  # int32[T, V]
    ego_action: np.ndarray  # int32[T]
    action_executed: np.ndarray  # bool[T]
    ego_collision: np.ndarray  # bool[T]
    ego_lane: np.ndarray  # int[T] lane containing the ego's centre
    outcome: int
    travel_time_s: float
    last_step: int  # the last step worth drawing (terminal state included)


def _field(record: Any, name: str) -> np.ndarray:
    if not hasattr(record, name):
        raise ValueError(f"record has no field {name!r}; expected a cidjax.world.EpisodeRecord")
    return np.asarray(getattr(record, name))


def _host_episode(record: Any) -> _Episode:
    """Pull an unbatched EpisodeRecord to numpy and check its shapes."""
    x = _field(record, "x")
    if x.ndim != 2:
        raise ValueError(
            f"record.x must have shape [T, V] (one episode), got {x.shape}; index a batched "
            "record first, e.g. jax.tree.map(lambda a: a[i], record)"
        )
    num_steps, num_vehicles = x.shape
    per_step_vehicle = ["y", "heading", "speed", "valid", "style"]
    arrays = {"x": x}
    for name in per_step_vehicle:
        arrays[name] = _field(record, name)
        if arrays[name].shape != (num_steps, num_vehicles):
            raise ValueError(
                f"record.{name} has shape {arrays[name].shape}, "
                f"expected {(num_steps, num_vehicles)}"
            )
    for name in ["time_s", "ego_action", "action_executed", "ego_collision", "alive"]:
        arrays[name] = _field(record, name)
        if arrays[name].shape != (num_steps,):
            raise ValueError(
                f"record.{name} has shape {arrays[name].shape}, expected {(num_steps,)}"
            )
    for name in ["length", "width"]:
        arrays[name] = _field(record, name)
        if arrays[name].shape != (num_vehicles,):
            raise ValueError(
                f"record.{name} has shape {arrays[name].shape}, expected {(num_vehicles,)}"
            )
    if not hasattr(record, "road"):
        raise ValueError("record has no field 'road'; expected a cidjax.world.EpisodeRecord")
    road = record.road
    num_lanes = int(_field(road, "num_lanes"))
    alive = arrays["alive"].astype(bool)
    # Draw up to the terminal state: one step past the last alive one (frozen afterwards).
    last_step = int(np.nonzero(alive)[0][-1]) + 1 if alive.any() else 0
    return _Episode(
        num_lanes=num_lanes,
        lane_width=float(_field(road, "lane_width")),
        length=float(_field(road, "length")),
        lane_start=_field(road, "lane_start_x").astype(np.float64)[:num_lanes],
        lane_end=_field(road, "lane_end_x").astype(np.float64)[:num_lanes],
        goal_x=float(_field(road, "goal_x")),
        dest_lane=int(_field(road, "dest_lane")),
        time_s=arrays["time_s"].astype(np.float64),
        x=x.astype(np.float64),
        y=arrays["y"].astype(np.float64),
        heading=arrays["heading"].astype(np.float64),
        speed=arrays["speed"].astype(np.float64),
        vlength=arrays["length"].astype(np.float64),
        vwidth=arrays["width"].astype(np.float64),
        valid=arrays["valid"].astype(bool),
        style=arrays["style"].astype(np.int64),
        ego_action=arrays["ego_action"].astype(np.int64),
        action_executed=arrays["action_executed"].astype(bool),
        ego_collision=arrays["ego_collision"].astype(bool),
        ego_lane=np.asarray(lane_index(road, arrays["y"][:, 0])).astype(np.int64),
        outcome=int(_field(record, "outcome")),
        travel_time_s=float(_field(record, "travel_time_s")),
        last_step=min(last_step, num_steps - 1),
    )


def _host_annotations(annotations: RenderAnnotations | None, episode: _Episode):
    """Validated (intent f64[T, V, 3] | None, style f64[T, V, 4] | None, title)."""
    if annotations is None:
        return None, None, None
    if not isinstance(annotations, RenderAnnotations):
        raise ValueError(
            f"annotations must be a RenderAnnotations or None, got {type(annotations).__name__}"
        )
    shape = episode.x.shape
    out = []
    for name, width in (("intent_probs", NUM_INTENTS), ("style_probs", NUM_STYLES)):
        value = getattr(annotations, name)
        if value is None:
            out.append(None)
            continue
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (*shape, width):
            raise ValueError(
                f"annotations.{name} has shape {value.shape}, expected {(*shape, width)} "
                "(steps, vehicles, classes) matching the record"
            )
        finite = value[np.isfinite(value).all(axis=-1)]
        if (finite < -1e-6).any() or (np.abs(finite.sum(axis=-1) - 1.0) > 1e-3).any():
            raise ValueError(
                f"annotations.{name}: every finite row must be a probability vector "
                "(non-negative, summing to 1); use NaN for 'no belief'"
            )
        out.append(value)
    return out[0], out[1], annotations.title


def _intervals_minus(a: tuple[float, float], b: tuple[float, float]) -> list[tuple[float, float]]:
    """Parts of interval `a` not covered by interval `b` (empty intervals have lo >= hi)."""
    lo, hi = a
    if lo >= hi:
        return []
    blo, bhi = b
    if blo >= bhi or bhi <= lo or blo >= hi:
        return [a]
    parts = []
    if blo > lo:
        parts.append((lo, blo))
    if bhi < hi:
        parts.append((bhi, hi))
    return parts


def _vehicle_corners(x, y, heading, length, width) -> np.ndarray:
    """f64[N, 4, 2] corners of oriented rectangles centred at (x, y)."""
    c, s = np.cos(heading), np.sin(heading)
    hl, hw = length / 2.0, width / 2.0
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
    dx = local[None, :, 0] * hl[:, None]
    dy = local[None, :, 1] * hw[:, None]
    cx = x[:, None] + c[:, None] * dx - s[:, None] * dy
    cy = y[:, None] + s[:, None] * dx + c[:, None] * dy
    return np.stack([cx, cy], axis=-1)


def _box(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


class _Panel:
    """One road view on an Axes: static road drawn once, dynamic artists updated per step."""

    def __init__(self, ax, episode: _Episode, window_m: tuple[float, float], intent, style):
        from matplotlib.collections import LineCollection, PolyCollection

        self.ax = ax
        self.ep = episode
        self.behind, self.ahead = window_m
        self.intent_probs = intent
        self.style_probs = style
        w = episode.lane_width
        road_top = episode.num_lanes * w
        ax.set_facecolor(OFFROAD_COLOR)
        ax.set_ylim(-0.6, road_top + 0.9)
        ax.set_aspect("equal", adjustable="box", anchor="C")
        ax.set_xticks([])
        ax.set_yticks([])
        for side in ax.spines.values():
            side.set_visible(False)
        self._draw_road()
        self.vehicle_layers = {}
        for code in [None, *Style]:
            face = EGO_COLOR if code is None else STYLE_FACE[code]
            hatch = "" if code is None else STYLE_HATCH[code]
            layer = PolyCollection(
                [], facecolors=face, edgecolors="black", linewidths=0.8, zorder=5
            )
            layer.set_hatch(hatch)
            layer.set_hatchcolor("black")
            ax.add_collection(layer)
            self.vehicle_layers[code] = layer
        self.strip = PolyCollection([], linewidths=0, zorder=2)
        ax.add_collection(self.strip)
        self.bars = PolyCollection([], edgecolors="black", linewidths=0.4, zorder=6)
        ax.add_collection(self.bars)
        self.collision_marks = LineCollection([], colors="red", linewidths=2.0, zorder=7)
        ax.add_collection(self.collision_marks)
        num_vehicles = episode.x.shape[1]
        self.speed_labels = [
            ax.text(
                0,
                0,
                "",
                fontsize=6.5,
                ha="right",
                va="center",
                color="white",
                zorder=8,
                clip_on=True,
            )
            for _ in range(num_vehicles)
        ]
        self.strip_label = ax.text(
            0, 0, "", fontsize=7, ha="left", va="center", color="white", zorder=8, clip_on=True
        )

    def _draw_road(self) -> None:
        from matplotlib.collections import LineCollection, PolyCollection

        ep, ax, w = self.ep, self.ax, self.ep.lane_width
        spans = [
            (max(0.0, float(lo)), min(ep.length, float(hi)))
            for lo, hi in zip(ep.lane_start, ep.lane_end, strict=True)
        ]
        lanes = [_box(lo, hi, i * w, (i + 1) * w) for i, (lo, hi) in enumerate(spans) if lo < hi]
        ax.add_collection(PolyCollection(lanes, facecolors=ASPHALT_COLOR, linewidths=0, zorder=1))
        dashed, solid = [], []
        empty = (0.0, 0.0)
        for b in range(ep.num_lanes + 1):
            below = spans[b - 1] if b >= 1 else empty
            above = spans[b] if b < ep.num_lanes else empty
            both = (max(below[0], above[0]), min(below[1], above[1]))
            yb = b * w
            if both[0] < both[1]:
                dashed.append([(both[0], yb), (both[1], yb)])
            for lo, hi in _intervals_minus(below, both) + _intervals_minus(above, both):
                solid.append([(lo, yb), (hi, yb)])
        for i, (lo, hi) in enumerate(spans):
            for cap in (lo, hi):
                if lo < hi and 0.0 < cap < ep.length:
                    solid.append([(cap, i * w), (cap, (i + 1) * w)])
        ax.add_collection(
            LineCollection(dashed, colors="white", linewidths=1.0, linestyles=(0, (3, 4)), zorder=3)
        )
        ax.add_collection(LineCollection(solid, colors="white", linewidths=1.6, zorder=3))
        # Goal: a checkered bar across the destination lane and a thin line across the road.
        road_top = ep.num_lanes * w
        ax.plot([ep.goal_x, ep.goal_x], [0, road_top], color=GOAL_COLOR, lw=0.8, zorder=3)
        squares, colors = [], []
        cell = w / 6.0
        lane0 = ep.dest_lane * w
        for col in range(2):
            for row in range(6):
                x0 = ep.goal_x + col * cell
                squares.append(_box(x0, x0 + cell, lane0 + row * cell, lane0 + (row + 1) * cell))
                colors.append("black" if (row + col) % 2 else "white")
        ax.add_collection(PolyCollection(squares, facecolors=colors, linewidths=0, zorder=3))
        ax.text(
            ep.goal_x + 2 * cell + 0.3,
            road_top + 0.45,
            "goal",
            fontsize=7,
            va="center",
            color="black",
            clip_on=True,
            zorder=8,
        )

    def update(self, t: int) -> None:
        """Move every dynamic artist to step `t` and the window to the ego."""
        ep, w = self.ep, self.ep.lane_width
        ego_x = ep.x[t, 0]
        self.ax.set_xlim(ego_x - self.behind, ego_x + self.ahead)
        valid = ep.valid[t].copy()
        valid[0] = True
        corners = _vehicle_corners(ep.x[t], ep.y[t], ep.heading[t], ep.vlength, ep.vwidth)
        codes = ep.style[t]
        self.vehicle_layers[None].set_verts(corners[:1])
        for code in Style:
            members = np.nonzero(valid & (codes == code) & (np.arange(len(codes)) > 0))[0]
            self.vehicle_layers[code].set_verts(corners[members])
        for v, label in enumerate(self.speed_labels):
            if not valid[v]:
                label.set_visible(False)
                continue
            label.set_visible(True)
            label.set_position((ep.x[t, v] - ep.vlength[v] / 2 - 0.4, ep.y[t, v]))
            label.set_text(f"{ep.speed[t, v]:.1f}")
        # Action strip: over the lane the action leads to, from the ego's front to the window.
        action = int(ep.ego_action[t])
        offset = {Action.LEFT_LANE_CHANGE: 1, Action.RIGHT_LANE_CHANGE: -1}.get(action, 0)
        ego_lane = int(ep.ego_lane[t])
        lane = int(np.clip(ego_lane + offset, 0, ep.num_lanes - 1))
        x0 = ego_x + ep.vlength[0] / 2
        x1 = ego_x + self.ahead
        lo, hi = max(x0, ep.lane_start[lane]), min(x1, ep.lane_end[lane])
        alpha = STRIP_ALPHA if ep.action_executed[t] else STRIP_ALPHA / 4
        color = ACTION_COLOR.get(action, "#888888")
        self.strip.set_verts(
            [_box(lo, hi, lane * w + 0.15, (lane + 1) * w - 0.15)] if lo < hi else []
        )
        self.strip.set_facecolor(color)
        self.strip.set_alpha(alpha)
        if ep.action_executed[t]:
            self.strip_label.set_text("")
        else:
            self.strip_label.set_text("not executed")
            self.strip_label.set_position((x0 + 1.0, (ego_lane + 0.5) * w))
        self._update_bars(t, valid, codes)
        if ep.ego_collision[t]:
            c = corners[0]
            self.collision_marks.set_segments([[c[0], c[2]], [c[1], c[3]]])
        else:
            self.collision_marks.set_segments([])

    def _update_bars(self, t: int, valid: np.ndarray, codes: np.ndarray) -> None:
        ep = self.ep
        verts, colors = [], []
        rows = [
            (self.intent_probs, [ACTION_COLOR[a] for a in Action]),
            (self.style_probs, [STYLE_FACE[s] for s in Style]),
        ]
        for v in range(1, ep.x.shape[1]):
            if not valid[v]:
                continue
            x0 = ep.x[t, v] - ep.vlength[v] / 2
            y0 = ep.y[t, v] + ep.vwidth[v] / 2 + _BAR_GAP_M
            level = 0
            for probs, palette in rows:
                if probs is None:
                    continue
                p = probs[t, v]
                if np.isfinite(p).all():
                    edges = x0 + ep.vlength[v] * np.concatenate([[0.0], np.cumsum(p)])
                    yb = y0 + level * _BAR_HEIGHT_M
                    for k in range(len(p)):
                        if edges[k + 1] > edges[k]:
                            verts.append(_box(edges[k], edges[k + 1], yb, yb + _BAR_HEIGHT_M))
                            colors.append(palette[k])
                level += 1
        self.bars.set_verts(verts)
        self.bars.set_facecolor(colors if colors else "none")


class _Canvas:
    """A figure of `rows` panels over one episode, with header texts; host-side, Agg."""

    def __init__(self, episode, rows, window_m, width_px, dpi, intent, style, title, legend):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        behind, ahead = window_m
        px_per_m = width_px / (behind + ahead)
        road_px = (episode.num_lanes * episode.lane_width + 1.5) * px_per_m
        panel_px = road_px + _HEADER_PX
        height_px = int(round(rows * panel_px + (_LEGEND_PX if legend else 0)))
        height_px += height_px % 2
        self.figure = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        self.figure.patch.set_facecolor("white")
        self.panels, self.headers, self.titles = [], [], []
        legend_frac = (_LEGEND_PX if legend else 0) / height_px
        for r in range(rows):
            top = 1.0 - (r * panel_px + _HEADER_PX) / height_px
            ax = self.figure.add_axes((0.0, top - road_px / height_px, 1.0, road_px / height_px))
            self.panels.append(_Panel(ax, episode, window_m, intent, style))
            header_y = top + (_HEADER_PX / 2) / height_px
            self.headers.append(
                self.figure.text(0.01, header_y, "", fontsize=8.5, va="center", family="monospace")
            )
            self.titles.append(
                self.figure.text(0.99, header_y, "", fontsize=8.5, va="center", ha="right")
            )
        self.title = title
        self.episode = episode
        self.legend = None
        self._legend_pixels = None
        if legend:
            self._legend(legend_frac / 2)

    def _legend(self, y: float) -> None:
        from matplotlib.patches import Patch

        handles = [Patch(facecolor=EGO_COLOR, edgecolor="black", label="ego")]
        for code in Style:
            handles.append(
                Patch(
                    facecolor=STYLE_FACE[code],
                    edgecolor="black",
                    hatch=STYLE_HATCH[code] * 2,
                    label=_STYLE_SHORT[code],
                )
            )
        for action, name in zip(Action, ["keep", "left", "right"], strict=True):
            handles.append(Patch(facecolor=ACTION_COLOR[action], alpha=0.8, label=name))
        self.legend = self.figure.legend(
            handles=handles,
            loc="center",
            bbox_to_anchor=(0.5, y),
            ncol=len(handles),
            fontsize=7,
            frameon=False,
            handlelength=1.6,
            columnspacing=1.0,
        )

    def set_step(self, row: int, t: int) -> None:
        ep = self.episode
        self.panels[row].update(t)
        action = int(ep.ego_action[t])
        name = Action(action).name if action in set(Action) else str(action)
        text = f"t = {ep.time_s[t]:6.2f} s   ego {ep.speed[t, 0]:5.2f} m/s   {name}"
        if t == ep.last_step and ep.outcome != Outcome.RUNNING:
            outcome = Outcome(ep.outcome).name if ep.outcome in set(Outcome) else ep.outcome
            text += f"   -> {outcome}"
            if ep.outcome == Outcome.SUCCESS:
                text += f" in {ep.travel_time_s:.2f} s"
        self.headers[row].set_text(text)
        self.titles[row].set_text(self.title or "")

    def pixels(self) -> np.ndarray:
        """uint8[H, W, 3] of the current drawing.

        The legend never changes: it is drawn once, its rows kept, and pasted into later
        frames (text is most of the Agg draw time).
        """
        if self.legend is not None and self._legend_pixels is not None:
            self.legend.set_visible(False)
            self.canvas.draw()
            self.legend.set_visible(True)
            image = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
            image[-self._legend_pixels.shape[0] :] = self._legend_pixels
            return image
        self.canvas.draw()
        image = np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
        if self.legend is not None:
            self._legend_pixels = image[-_LEGEND_PX:].copy()
        return image


def _check_window(window_m: tuple[float, float]) -> tuple[float, float]:
    behind, ahead = (float(v) for v in window_m)
    if not (behind >= 0 and ahead > 0):
        raise ValueError(f"window_m must be (behind >= 0, ahead > 0) metres, got {window_m}")
    return behind, ahead


@contextmanager
def _atomic_output(path: str | os.PathLike, suffixes: Sequence[str]) -> Iterator[Path]:
    """Yield a temp path next to `path`; rename it onto `path` only if the block succeeds."""
    target = Path(path)
    if target.suffix.lower() not in suffixes:
        raise ValueError(f"path {str(target)!r} must end with one of {sorted(suffixes)}")
    with atomic_path(target, make_parents=False) as tmp:
        yield tmp


def _theme_colors() -> list[tuple[int, int, int]]:
    """Exact RGB of every flat colour a frame uses, strips blended over the asphalt included."""
    from matplotlib.colors import to_rgb

    names = [EGO_COLOR, *STYLE_FACE.values(), ASPHALT_COLOR, OFFROAD_COLOR, "black", "white"]
    names += ["red", *ACTION_COLOR.values()]
    rgb = [np.array(to_rgb(c)) for c in names]
    asphalt = np.array(to_rgb(ASPHALT_COLOR))
    for color in ACTION_COLOR.values():
        for alpha in (STRIP_ALPHA, STRIP_ALPHA / 4):
            rgb.append(alpha * np.array(to_rgb(color)) + (1 - alpha) * asphalt)
    out = []
    for c in rgb:
        c8 = tuple(int(v) for v in np.round(c * 255))
        if c8 not in out:
            out.append(c8)
    return out


def _gif_palette(first: Any) -> Any:
    """A fixed 256-colour palette for the whole GIF: the theme colours exactly, then the
    median-cut colours of the first frame (anti-aliased edges). Fixed -> no flicker, fast."""
    from PIL import Image

    theme = _theme_colors()
    rest = first.quantize(colors=256 - len(theme), method=Image.Quantize.MEDIANCUT)
    flat = [v for c in theme for v in c] + rest.getpalette()[: 3 * (256 - len(theme))]
    flat += [0] * (768 - len(flat))
    palette = Image.new("P", (1, 1))
    palette.putpalette(flat)
    return palette


def gif_steps(record: Any, stride: int = 2) -> list[int]:
    """Steps `render_gif` draws: every `stride`-th up to the terminal state, which is included."""
    if int(stride) < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride}")
    last = _host_episode(record).last_step
    steps = list(range(0, last + 1, int(stride)))
    if steps[-1] != last:
        steps.append(last)
    return steps


def render_frame(
    record: Any,
    t: int,
    *,
    annotations: RenderAnnotations | None = None,
    window_m: tuple[float, float] = (20.0, 60.0),
    width_px: int = 960,
    legend: bool = True,
) -> np.ndarray:
    """One frame of step `t` as uint8[H, W, 3] RGB (the image `render_gif` writes for t)."""
    episode = _host_episode(record)
    num_steps = episode.x.shape[0]
    if not 0 <= int(t) < num_steps:
        raise ValueError(f"t must be a step in [0, {num_steps - 1}], got {t}")
    intent, style, title = _host_annotations(annotations, episode)
    canvas = _Canvas(
        episode, 1, _check_window(window_m), width_px, 96, intent, style, title, legend
    )
    canvas.set_step(0, int(t))
    return canvas.pixels()


def render_gif(
    record: Any,
    path: str | os.PathLike,
    *,
    annotations: RenderAnnotations | None = None,
    stride: int = 2,
    fps: float | None = None,
    window_m: tuple[float, float] = (20.0, 60.0),
    width_px: int = 960,
    legend: bool = True,
    progress: bool = True,
) -> int:
    """Write an animated GIF of one episode; returns the number of frames written.

    Args:
      record: an unbatched `EpisodeRecord` (arrays `[T, V]`).
      path: output file, must end with `.gif`; written to a temp file then renamed.
      annotations: optional beliefs to draw beside the exo-vehicles (`RenderAnnotations`).
      stride: draw every `stride`-th step (the terminal state is always the last frame).
      fps: frames per second; default real time, `1 / (STEP_SECONDS * stride)`.
      window_m: (behind, ahead) of the ego, metres; the view follows the ego.
      width_px: image width in pixels; the height follows from the number of lanes.
      legend: draw the colour key under the road.
      progress: show a tqdm bar.

    Frames are `gif_steps(record, stride)`. Rendering is O(frames): about 20 ms a frame on
    one CPU core at the default size (see docs/world-render.md).
    """
    from PIL import Image
    from tqdm import tqdm

    episode = _host_episode(record)
    intent, style, title = _host_annotations(annotations, episode)
    window = _check_window(window_m)
    steps = gif_steps(record, stride)
    if fps is None:
        fps = 1.0 / (STEP_SECONDS * int(stride))
    if not float(fps) > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    duration_ms = max(20, int(round(1000.0 / float(fps))))
    canvas = _Canvas(episode, 1, window, width_px, 96, intent, style, title, legend)

    def frames() -> Iterator[Any]:
        palette = None
        for t in tqdm(steps, desc="render gif", unit="frame", disable=not progress, leave=False):
            canvas.set_step(0, t)
            image = Image.fromarray(canvas.pixels())
            if palette is None:
                palette = _gif_palette(image)
            yield image.quantize(palette=palette, dither=Image.Dither.NONE)

    with _atomic_output(path, [".gif"]) as tmp:
        images = frames()
        first = next(images)
        first.save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images,
            duration=duration_ms,
            loop=0,
            disposal=1,
            optimize=False,
        )
    return len(steps)


def strip_steps(record: Any, *, times_s: Sequence[float] | None = None, num_frames: int = 4):
    """Steps `render_strip` draws: nearest to `times_s`, else `num_frames` evenly spaced."""
    episode = _host_episode(record)
    last = episode.last_step
    if times_s is not None:
        times = np.asarray(times_s, dtype=np.float64).reshape(-1)
        if times.size == 0:
            raise ValueError("times_s must name at least one time")
        t_end = episode.time_s[last]
        bad = times[(times < episode.time_s[0] - 1e-6) | (times > t_end + 1e-6)]
        if bad.size:
            raise ValueError(
                f"times_s {bad.tolist()} outside the episode [{episode.time_s[0]:.2f}, "
                f"{t_end:.2f}] s"
            )
        return [int(np.argmin(np.abs(episode.time_s[: last + 1] - t))) for t in times]
    if int(num_frames) < 1:
        raise ValueError(f"num_frames must be >= 1, got {num_frames}")
    return [int(round(v)) for v in np.linspace(0, last, int(num_frames))]


def render_strip(
    record: Any,
    path: str | os.PathLike,
    *,
    times_s: Sequence[float] | None = None,
    num_frames: int = 4,
    annotations: RenderAnnotations | None = None,
    window_m: tuple[float, float] = (20.0, 60.0),
    width_px: int = 960,
    legend: bool = True,
) -> list[int]:
    """Write a strip of frames (stacked rows, like one row of the paper's Fig. 1).

    Args:
      record: an unbatched `EpisodeRecord`.
      path: `.png`, `.pdf` or `.svg`; written to a temp file then renamed.
      times_s: episode times (s) to show, nearest step each; default `num_frames` steps
        evenly spaced from the start to the terminal state.
      annotations: as in `render_gif`.
      window_m: as in `render_gif`.
      width_px: as in `render_gif`.
      legend: as in `render_gif`.

    Returns the steps drawn, top row first.
    """
    episode = _host_episode(record)
    intent, style, title = _host_annotations(annotations, episode)
    window = _check_window(window_m)
    steps = strip_steps(record, times_s=times_s, num_frames=num_frames)
    with _atomic_output(path, [".png", ".pdf", ".svg"]) as tmp:
        canvas = _Canvas(episode, len(steps), window, width_px, 96, intent, style, title, legend)
        for row, t in enumerate(steps):
            canvas.set_step(row, t)
        canvas.figure.savefig(tmp, format=Path(path).suffix.lower()[1:], dpi=96)
    return steps
