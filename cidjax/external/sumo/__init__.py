"""Eclipse SUMO as a world for cidjax's agents (extra `sumo`: eclipse-sumo, libsumo).

SUMO runs in-process through `libsumo`; nothing here is imported by `import cidjax`.

- `runtime`: finds SUMO in the pip wheels (`SUMO_HOME`), imports `libsumo`, runs
  `netconvert`.
- `network`: a cidjax `Road` as a SUMO network (plain XML nodes, edges and connections
  through `netconvert`): one edge per stretch with the same lanes, lanes at cidjax's
  lateral positions, lane drops and merges as edges with fewer or more lanes.
- `styles`: cidjax's four driving styles as SUMO vTypes (Krauss car following, the
  SL2015 sublane lane-change model, per-driver vType distributions) and the TraCI
  commands that add what SUMO's parameters do not (sudden braking, in-lane oscillation,
  started-and-aborted lane changes, style switches).
- `world`: `SumoWorld`, one episode of a cidjax scenario in SUMO: the ego driven by an
  agent's `EgoCommand` through cidjax's ego controller, the `Observation` from SUMO's
  poses, SUMO's collision detection and cidjax's oriented-box test.
- `evaluate`: `cidjax evaluate --world sumo` (the same suites, seeds and output files as
  cidjax's world) and one rendered episode for `cidjax simulate --world sumo`.
"""
