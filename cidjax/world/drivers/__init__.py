"""Exo-vehicle drivers, one concern per module (all vectorised over vehicles, unbatched).

- `idm`: IDM car following (NORMAL longitudinal).
- `mobil`: MOBIL-style gap-accepting lane-change decisions (NORMAL lateral decisions).
- `erratic`: longitudinally erratic manoeuvres and laterally erratic lane-change events.
- `lateral`: lane-change reference profiles, in-lane oscillation and lateral tracking.
- `human`: human variability (acceleration noise, in-lane offset and wander, hesitation).
"""

import jax


def sample_range(key: jax.Array, shape: tuple[int, ...], bounds: tuple[float, float]) -> jax.Array:
    """Uniform draws in `bounds` = (lo, hi) (a config range, sampled per vehicle), f32 `shape`."""
    lo, hi = bounds
    return lo + (hi - lo) * jax.random.uniform(key, shape)
