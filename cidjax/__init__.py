"""cidjax: context, intent and driving-style aware POMDP planning for urban driving, in JAX.

Subpackages, one idea each:

- `cidjax.road`: the road context (lanes, widths, lane existence, destination).
- `cidjax.trajectory`: Frenet polynomials and the time-to-collision speed rule (eq. 3, 4).
- `cidjax.world`: the batched traffic simulator the ego drives in.
- `cidjax.despot`: the generic IS-DESPOT online POMDP solver.
- `cidjax.inference`: intent and driving-style classifiers and the Bayes filter.
- `cidjax.cid`: the CID POMDP model and the planner variants of the paper.
- `cidjax.baselines`: reactive and SimMobility-like rule-based drivers.
- `cidjax.evaluation`: closed-loop batch evaluation, tables and pictures.
"""

from cidjax.types import Action, Intent, Style

__all__ = ["Action", "Intent", "Style"]
__version__ = "0.4.0"
