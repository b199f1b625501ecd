"""Worlds that are not cidjax's own, driving the same agents through `cidjax.interface`.

One sub-package per simulator, each behind its own extra and imported only when used:

- `cidjax.external.highway_env`: highway-env's `highway-v0` and `merge-v0` (extra
  `highway`): its lanes as a `Road`, its vehicles as the `Observation`, the agent's
  `EgoCommand` as the ego's steering and acceleration, cidjax's four driving styles as
  highway-env vehicle classes, and `cidjax evaluate --world highway-env`.
- `cidjax.external.sumo`: Eclipse SUMO through libsumo (extra `sumo`): each scenario as
  a SUMO network, SUMO's own car-following and sublane lane-change drivers, cidjax's
  erratic styles as SUMO parameters and TraCI commands, the ego driven by the agent,
  both collision checks, and `cidjax evaluate --world sumo`.

Nothing here is imported by `import cidjax`; a world adapter imports the interface, the
planning and evaluation packages, never the other way round.
"""
