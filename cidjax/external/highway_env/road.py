"""highway-env road geometry as a cidjax `Road`, and the frame change between the two.

highway-env's straight lanes run along +x with `y` growing to the **right** (lane 0 of a
`straight_road_network` is the leftmost, at `y = 0`); cidjax's `y` grows to the left
with `y = 0` at the right edge of its lane 0 (the rightmost). Both share `x`. So
`y_cidjax = y_right_edge - y_highway` and `heading_cidjax = -heading_highway`, where
`y_right_edge` is the right edge of the rightmost straight lane.

Every straight lane parallel to x and side by side with the others is a cidjax lane slot
(lanes at the same lateral position, e.g. the `a->b`, `b->c`, `c->d` pieces of
`merge-v0`, join into one lane spanning their union). The approach ramp of `merge-v0`
(a straight piece away from the road, then a `SineLane`) is not a lane of the `Road`: a
vehicle on it is observed at its real position, beside the road, until it reaches the
merge lane. Lane widths are highway-env's (4 m by default).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cidjax.errors import UserError
from cidjax.road import MAX_LANES, Road, make_road

_Y_TOLERANCE = 0.05
"""m: straight lanes whose centres are this close share a lane slot."""


@dataclasses.dataclass(frozen=True)
class LaneGeometry:
    """The straight lanes of a highway-env road, in cidjax's lane order.

    Attributes:
      y_highway: centre `y` (highway-env frame, m) of cidjax lane 0, 1, ... (rightmost
        first).
      start_x, end_x: m, where each lane exists.
      width: m, the common lane width.
      speed_limit: m/s, the highest lane speed limit.
      y_right_edge: m (highway-env frame), the right edge of cidjax lane 0.
    """

    y_highway: tuple[float, ...]
    start_x: tuple[float, ...]
    end_x: tuple[float, ...]
    width: float
    speed_limit: float
    y_right_edge: float

    @property
    def num_lanes(self) -> int:
        return len(self.y_highway)

    @property
    def length(self) -> float:
        return max(self.end_x)


def lane_geometry(network) -> LaneGeometry:
    """The straight lanes of a highway-env `RoadNetwork` (`env.unwrapped.road.network`).

    Raises:
      UserError: no straight lane along +x, lanes of different widths, a lane made of
        disjoint pieces or more than `MAX_LANES` lanes (a road cidjax cannot represent).
    """
    from highway_env.road.lane import StraightLane

    pieces: list[tuple[float, float, float, float, float]] = []
    for _from, tos in network.graph.items():
        for _to, lanes in tos.items():
            for lane in lanes:
                if not isinstance(lane, StraightLane):
                    continue
                start, end = np.asarray(lane.start, float), np.asarray(lane.end, float)
                if abs(end[1] - start[1]) > 1e-6 or end[0] <= start[0]:
                    continue
                limit = lane.speed_limit if lane.speed_limit is not None else np.nan
                pieces.append((float(start[1]), float(start[0]), float(end[0]), lane.width, limit))
    if not pieces:
        raise UserError(
            "highway-env road has no straight lane along +x; supported roads: the straight "
            "lanes of highway-v0 and merge-v0"
        )
    widths = {round(p[3], 6) for p in pieces}
    if len(widths) != 1:
        raise UserError(f"highway-env lanes must share one width, got widths {sorted(widths)} m")
    width = float(widths.pop())
    slots: list[list[tuple[float, float, float, float, float]]] = []
    for piece in sorted(pieces):
        if slots and abs(slots[-1][0][0] - piece[0]) < _Y_TOLERANCE:
            slots[-1].append(piece)
        else:
            slots.append([piece])
    # Only the lanes side by side with the leftmost one form the road: a straight piece
    # farther out (the approach ramp of merge-v0 before it bends in) is beside it.
    adjacent = [slots[0]]
    for slot in slots[1:]:
        if abs(slot[0][0] - adjacent[-1][0][0] - width) > _Y_TOLERANCE:
            break
        adjacent.append(slot)
    slots = adjacent
    if len(slots) > MAX_LANES:
        raise UserError(f"highway-env road has {len(slots)} lanes; cidjax allows 1..{MAX_LANES}")
    ys, starts, ends = [], [], []
    for slot in reversed(slots):  # largest highway-env y = rightmost = cidjax lane 0
        spans = sorted((p[1], p[2]) for p in slot)
        lo, hi = spans[0]
        for a, b in spans[1:]:
            if a > hi + 1e-3:
                raise UserError(
                    f"highway-env lane at y={slot[0][0]} m has a gap between x={hi} and {a} m; "
                    "cidjax lanes are one interval"
                )
            hi = max(hi, b)
        ys.append(slot[0][0])
        starts.append(lo)
        ends.append(hi)
    limits = [p[4] for p in pieces if np.isfinite(p[4])]
    return LaneGeometry(
        y_highway=tuple(ys),
        start_x=tuple(starts),
        end_x=tuple(ends),
        width=width,
        speed_limit=float(max(limits)) if limits else 30.0,
        y_right_edge=float(ys[0] + 0.5 * width),
    )


def make_env_road(geometry: LaneGeometry, goal_x: float, dest_lane: int) -> Road:
    """The cidjax `Road` of `geometry` with the goal `goal_x` m (clipped to the road's
    length) and destination lane `dest_lane` (cidjax index, 0 = rightmost)."""
    length = geometry.length
    return make_road(
        geometry.num_lanes,
        lane_width=geometry.width,
        length=length,
        speed_limit=geometry.speed_limit,
        lane_start_x=list(geometry.start_x),
        lane_end_x=list(geometry.end_x),
        goal_x=float(min(max(goal_x, 1e-3), length)),
        dest_lane=dest_lane,
    )


def to_cidjax_y(geometry: LaneGeometry, y_highway):
    """Lateral position (m) from highway-env's frame (y right) to cidjax's (y left)."""
    return geometry.y_right_edge - np.asarray(y_highway, np.float64)


def to_highway_y(geometry: LaneGeometry, y_cidjax):
    """Lateral position (m) from cidjax's frame to highway-env's."""
    return geometry.y_right_edge - np.asarray(y_cidjax, np.float64)


def cidjax_lane(geometry: LaneGeometry, y_cidjax: float) -> int:
    """The cidjax lane index of a lateral position (clipped to the lanes)."""
    lane = int(np.floor(y_cidjax / geometry.width))
    return int(np.clip(lane, 0, geometry.num_lanes - 1))
