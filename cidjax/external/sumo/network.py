"""A cidjax `Road` as a SUMO network: plain XML through `netconvert`.

The road is cut at every `lane_start_x` and `lane_end_x` into stretches with the same
lanes; each stretch is one SUMO edge (`e0`, `e1`, ... in driving order) with the lanes
that exist over all of it, side by side (SUMO lane `j` of edge `k` is cidjax lane
`lowest_lane[k] + j`; SUMO and cidjax both count lanes from the right). Nodes join the
edges with zero-size junctions (`radius="0"`), and explicit connections link each cidjax
lane to itself across a junction, so a lane drop is an edge with fewer lanes whose
dropped lane has no connection (SUMO's drivers leave it), and a merge an edge with a
lane that has none coming in.

Frames: SUMO's `y` grows to the left of the driving direction (+x) like cidjax's, so
positions map one to one: each edge's shape is drawn along its left border
`y = (highest_lane + 1) * lane_width` with `spreadType="right"`, and lane `i`'s centre is
at `(i + 0.5) * lane_width` as in `cidjax.road`. SUMO places a vehicle by its front
bumper; cidjax by its centre (`front = centre + length / 2` along the heading).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from xml.sax.saxutils import quoteattr

import jax
import numpy as np

from cidjax.errors import UserError
from cidjax.external.sumo.runtime import run_netconvert
from cidjax.road import Road

MIN_EDGE_M = 0.5
"""m: the shortest stretch between two lane ends SUMO gets as an edge of its own."""


@dataclasses.dataclass(frozen=True)
class Stretch:
    """One SUMO edge: cidjax lanes `lo..hi` exist over `[start_x, end_x]` m."""

    edge: str
    start_x: float
    end_x: float
    lo: int
    hi: int

    @property
    def num_lanes(self) -> int:
        return self.hi - self.lo + 1

    def has_lane(self, lane: int) -> bool:
        return self.lo <= lane <= self.hi


@dataclasses.dataclass(frozen=True)
class Network:
    """A road's SUMO network on disk and how its edges map to cidjax lanes.

    Attributes:
      path: the `.net.xml` file.
      stretches: the edges in driving order.
      lane_width: m; speed_limit: m/s; length: m.
    """

    path: Path
    stretches: tuple[Stretch, ...]
    lane_width: float
    speed_limit: float
    length: float

    def stretch_at(self, x: float) -> int:
        """Index of the edge that holds longitudinal position `x` m (clipped to the road)."""
        for k, stretch in enumerate(self.stretches):
            if x < stretch.end_x:
                return k
        return len(self.stretches) - 1

    def route(self, first: int) -> list[str]:
        """Edge ids from edge `first` to the end of the road."""
        return [s.edge for s in self.stretches[first:]]

    def place(self, x_front: float, lane: int, where: str) -> tuple[int, int, float]:
        """(edge index, SUMO lane index, front position on the edge m) of a vehicle whose
        front bumper is at `x_front` in cidjax lane `lane`. Raises UserError naming
        `where` when that lane is not part of the edge there."""
        k = self.stretch_at(x_front)
        stretch = self.stretches[k]
        if not stretch.has_lane(lane):
            raise UserError(
                f"{where}: lane {lane} does not exist at x={x_front:.1f} m in the SUMO network "
                f"(edge {stretch.edge} has lanes {stretch.lo}..{stretch.hi})"
            )
        return k, lane - stretch.lo, float(x_front - stretch.start_x)


def road_values(road: Road) -> dict:
    """The road's fields as host Python numbers (lanes past num_lanes dropped)."""
    host = jax.tree.map(np.asarray, road)
    n = int(host.num_lanes)
    return {
        "num_lanes": n,
        "lane_width": float(host.lane_width),
        "length": float(host.length),
        "speed_limit": float(host.speed_limit),
        "lane_start_x": [float(v) for v in host.lane_start_x[:n]],
        "lane_end_x": [float(v) for v in host.lane_end_x[:n]],
        "goal_x": float(host.goal_x),
        "dest_lane": int(host.dest_lane),
    }


def stretches_of(road: Road) -> tuple[Stretch, ...]:
    """The road cut into edges of constant lanes (see the module doc).

    Raises:
      UserError: naming `road.lane_start_x` / `road.lane_end_x` where no lane exists
        over a stretch, where the lanes of a stretch are not side by side (a missing lane
        between two), or where two consecutive stretches share no lane (nothing drives
        on).
    """
    values = road_values(road)
    starts, ends = values["lane_start_x"], values["lane_end_x"]
    length = values["length"]
    cuts = sorted({0.0, length, *starts, *ends})
    merged = [cuts[0]]
    for cut in cuts[1:]:
        if cut - merged[-1] >= MIN_EDGE_M:
            merged.append(cut)
        else:
            merged[-1] = cut if cut == length else merged[-1]
    stretches: list[Stretch] = []
    for a, b in zip(merged[:-1], merged[1:], strict=True):
        mid = 0.5 * (a + b)
        lanes = [i for i in range(values["num_lanes"]) if starts[i] <= mid <= ends[i]]
        if not lanes:
            raise UserError(
                f"SUMO cannot build road: no lane exists over x in [{a:.1f}, {b:.1f}] m "
                f"(road.lane_start_x={starts}, road.lane_end_x={ends})"
            )
        if lanes != list(range(lanes[0], lanes[-1] + 1)):
            raise UserError(
                f"SUMO cannot build road: over x in [{a:.1f}, {b:.1f}] m the lanes {lanes} are "
                "not side by side (a SUMO edge has no gap between lanes); change "
                f"road.lane_start_x={starts} or road.lane_end_x={ends}"
            )
        stretch = Stretch(f"e{len(stretches)}", a, b, lanes[0], lanes[-1])
        if stretches and (stretch.hi < stretches[-1].lo or stretch.lo > stretches[-1].hi):
            raise UserError(
                f"SUMO cannot build road: lanes {stretches[-1].lo}..{stretches[-1].hi} end at "
                f"x={a:.1f} m and lanes {stretch.lo}..{stretch.hi} begin there, so no lane "
                f"goes on (road.lane_start_x={starts}, road.lane_end_x={ends})"
            )
        stretches.append(stretch)
    return tuple(stretches)


def plain_xml(road: Road) -> tuple[str, str, str, tuple[Stretch, ...]]:
    """(nodes, edges, connections) plain-XML texts of the road, and its stretches."""
    values = road_values(road)
    width = values["lane_width"]
    stretches = stretches_of(road)
    top = values["num_lanes"] * width
    xs = [stretches[0].start_x] + [s.end_x for s in stretches]
    nodes = ["<nodes>"]
    for k, x in enumerate(xs):
        radius = ' radius="0"' if 0 < k < len(xs) - 1 else ""
        nodes.append(f'  <node id="n{k}" x="{x:.3f}" y="{top:.3f}" type="priority"{radius}/>')
    nodes.append("</nodes>")
    edges = ["<edges>"]
    for k, s in enumerate(stretches):
        left = (s.hi + 1) * width
        edges.append(
            f'  <edge id={quoteattr(s.edge)} from="n{k}" to="n{k + 1}" numLanes="{s.num_lanes}" '
            f'width="{width:.3f}" speed="{values["speed_limit"]:.3f}" spreadType="right" '
            f'shape="{s.start_x:.3f},{left:.3f} {s.end_x:.3f},{left:.3f}"/>'
        )
    edges.append("</edges>")
    connections = ["<connections>"]
    for a, b in zip(stretches[:-1], stretches[1:], strict=True):
        for lane in range(max(a.lo, b.lo), min(a.hi, b.hi) + 1):
            connections.append(
                f'  <connection from="{a.edge}" to="{b.edge}" fromLane="{lane - a.lo}" '
                f'toLane="{lane - b.lo}"/>'
            )
    connections.append("</connections>")
    return (
        "\n".join(nodes) + "\n",
        "\n".join(edges) + "\n",
        "\n".join(connections) + "\n",
        stretches,
    )


def build_network(road: Road, folder: Path | str, name: str = "road") -> Network:
    """Write the road's plain XML into `folder` and convert it to `<name>.net.xml`.

    Raises:
      UserError: the road cannot be a SUMO network (see `stretches_of`), or netconvert
        refused it.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    nodes, edges, connections, stretches = plain_xml(road)
    paths = {kind: folder / f"{name}.{kind}.xml" for kind in ("nod", "edg", "con")}
    for kind, text in zip(("nod", "edg", "con"), (nodes, edges, connections), strict=True):
        paths[kind].write_text(text)
    net = folder / f"{name}.net.xml"
    run_netconvert(
        [
            "--node-files", str(paths["nod"]),
            "--edge-files", str(paths["edg"]),
            "--connection-files", str(paths["con"]),
            "--output-file", str(net),
            "--no-turnarounds", "true",
            "--junctions.corner-detail", "0",
            "--offset.disable-normalization", "true",
            "--no-warnings", "true",
        ],
        "road",
    )  # fmt: skip
    values = road_values(road)
    return Network(
        path=net,
        stretches=stretches,
        lane_width=values["lane_width"],
        speed_limit=values["speed_limit"],
        length=values["length"],
    )


def read_lanes(path: Path | str) -> dict[str, list[tuple[float, float, float, float]]]:
    """Per edge id, its lanes' (x0, y0, x1, y1) centre-line ends, SUMO index order, read
    back from a `.net.xml` with sumolib (internal junction lanes left out)."""
    import sumolib

    net = sumolib.net.readNet(str(path))
    out: dict[str, list[tuple[float, float, float, float]]] = {}
    for edge in net.getEdges():
        lanes = []
        for lane in edge.getLanes():
            shape = lane.getShape()
            (x0, y0), (x1, y1) = shape[0], shape[-1]
            lanes.append((float(x0), float(y0), float(x1), float(y1)))
        out[edge.getID()] = lanes
    return out
