"""Labelled 1 s windows from simulated episodes, split by episode, cached on disk.

`load_dataset(spec)` returns `DatasetSplits(train, val, test)`. Generation is one
jitted, vmapped call over episodes (drivers' styles drawn in `spec.style_balance`),
then every window of 5 valid poses of every exo-vehicle becomes a sample
(`window_stride` subsamples a track). The label of a window is the ground truth at its
LAST pose (`t_end`): the intent being executed and the style of the driver now.
Episodes, never windows, are assigned to train/val/test, so test drivers are unseen.
For the intent task, windows within 1 s after a lane change ended or was aborted are
left out (`SETTLE_STEPS`) and the windows of each split are subsampled to `spec.intent_balance`
(`WindowSet.intent_keep`); tracks used by the Bayes-filter evaluation keep every window.
The cache file is `<cache_dir>/<cache_key(spec)>.npz` (spec hash, format version and
world-config hash), written to a temp file then renamed.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cidjax.inference import features as feat
from cidjax.inference.config import DatasetSpec
from cidjax.io import atomic_path
from cidjax.types import NUM_INTENTS, NUM_STYLES, Intent

SPLITS = ("train", "val", "test")
SETTLE_STEPS = 4
"""Windows ending within this many steps (1 s) after a lane change ENDED or TURNED BACK
(an aborted change) are left out of the intent data: the world's label switches (to KEEP,
or to the opposite direction) when the manoeuvre's reference does, while the car is
still moving the old way (ambiguous, as the windows right after a Lane_ID change in
`ngsim`). Windows at the START of a lane change are kept (and are the hard ones)."""


def default_cache_dir() -> Path:
    """`$CIDJAX_CACHE_DIR/datasets`, else `~/.cache/cidjax/datasets`."""
    root = os.environ.get("CIDJAX_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "cidjax"
    return base / "datasets"


@dataclasses.dataclass(frozen=True)
class WindowSet:
    """Windows of one split (numpy, host side).

    Attributes:
      windows: `f32[N, W, 5]` intent features `[dx, dy, ll, rl, d_center]` (W =
        `DatasetSpec.window_steps`).
      intent, style: `int32[N]` labels at the window's last pose.
      episode, vehicle, t_end: `int32[N]` where the window comes from (global episode
        index, vehicle slot, index of its last pose).
      intent_keep: `bool[N]` window kept after rebalancing to `intent_balance`.
    """

    windows: np.ndarray
    intent: np.ndarray
    style: np.ndarray
    episode: np.ndarray
    vehicle: np.ndarray
    t_end: np.ndarray
    intent_keep: np.ndarray

    def __len__(self) -> int:
        return int(self.windows.shape[0])

    def task_arrays(self, task: str) -> tuple[np.ndarray, np.ndarray]:
        """`(X f32[N', W, F], y int32[N'])` for "intent" (rebalanced, F = 5) or "style" (F = 3)."""
        if task == "intent":
            m = self.intent_keep
            present = np.bincount(self.intent[m], minlength=NUM_INTENTS)
            if np.any(present == 0):
                raise ValueError(
                    f"intent windows per class {present.tolist()}: a class is missing from "
                    "this split; generate more episodes (dataset.num_episodes/episode_steps)"
                )
            return self.windows[m], self.intent[m]
        if task == "style":
            return self.windows[..., list(feat.STYLE_FROM_INTENT)], self.style
        raise ValueError(f"task must be 'intent' or 'style'; got {task!r}")


@dataclasses.dataclass(frozen=True)
class DatasetSplits:
    train: WindowSet
    val: WindowSet
    test: WindowSet

    def split(self, name: str) -> WindowSet:
        if name not in SPLITS:
            raise ValueError(f"split must be one of {list(SPLITS)}; got {name!r}")
        return getattr(self, name)


def episode_windows(
    record, key: jax.Array, noise_std=(0.0, 0.0), window_steps: int = feat.WINDOW_STEPS
):
    """All windows of one episode record (unbatched; vmap over episodes).

    Args:
      record: an `EpisodeRecord` (or any pytree with `road, x, y, valid, intent, style`,
        arrays `[T, V]`, optional `alive: bool[T]`); vehicle 0 (the ego) is excluded by
        the caller's mask. Poses after the episode ended (`alive` False) are invalid.
      key: PRNG key of the observation noise.
      noise_std: `(std_x, std_y)` m.
      window_steps: W, feature steps per window (static; the paper's 4).

    Returns:
      `(windows f32[T-W, V, W, 5], valid bool[T-W, V], intent, style int32[T-W, V],
      settling bool[T-W, V])`, window j ending at pose j + W; `settling`: a LANE_KEEP
      window within `SETTLE_STEPS` after a lane change ended (excluded from intent data).
    """
    x, y = feat.add_pose_noise(key, record.x, record.y, noise_std[0], noise_std[1])
    steps = jnp.moveaxis(feat.trajectory_features(record.road, x, y), -2, 0)
    present = record.valid
    if hasattr(record, "alive"):  # a finished episode is frozen: its poses are not motion
        present = present & record.alive[:, None]
    step_valid = present[1:] & present[:-1]
    windows, valid = feat.sliding_windows(steps, step_valid, window_steps)
    last = window_steps
    t = record.intent.shape[0]
    now = record.intent[last:]
    # A lane change ended or turned back (abort) within the last SETTLE_STEPS poses.
    ended = [
        (record.intent[last - k : t - k] != Intent.LANE_KEEP)
        & (record.intent[last - k : t - k] != now)
        for k in range(1, SETTLE_STEPS + 1)
    ]
    settling = jnp.stack(ended).any(0)
    return windows, valid, record.intent[last:], record.style[last:], settling


def _styles_for(spec: DatasetSpec) -> np.ndarray:
    """`int32[E, V]` driver styles in `spec.style_balance` (exact counts, shuffled)."""
    n = spec.num_episodes * spec.num_vehicles
    counts = np.floor(np.asarray(spec.style_balance) * n).astype(int)
    counts[np.argmax(spec.style_balance)] += n - counts.sum()
    styles = np.repeat(np.arange(NUM_STYLES), counts)
    np.random.default_rng(spec.seed).shuffle(styles)
    return styles.reshape(spec.num_episodes, spec.num_vehicles).astype(np.int32)


def generate_records(spec: DatasetSpec):
    """Episode records `[E, T, V]` of the spec's generator (one vmapped jitted call)."""
    styles = jnp.asarray(_styles_for(spec))
    keys = jax.random.split(jax.random.key(spec.seed), spec.num_episodes)
    if spec.generator == "synthetic":
        from cidjax.inference.synthetic import synthetic_episode

        fn = jax.jit(jax.vmap(lambda k, s: synthetic_episode(k, s, spec.episode_steps)))
        return fn(keys, styles), np.ones((spec.num_vehicles,), bool)
    return _world_records(spec, keys, styles)


WORLD_ROAD = {"num_lanes": (2, 3), "lane_width": 3.0, "length": 1000.0, "speed_limit": 13.0}
"""Roads of the world-generated datasets: 2 or 3 lanes (one per episode, equally likely),
the paper's 3 m lanes, an urban speed limit."""

WORLD_DESIRED_SPEED = (4.0, 14.0)
"""m/s: every exo driver's desired speed is uniform in this range (`dataset.desired_speed`,
this by default), so that slow normal drivers (scenario 5's 5-7 m/s) and fast erratic
ones are both in the training data and speed alone never gives a style away."""

WORLD_INTENSITY = (0.8, 1.2)
"""Scale of the erratic magnitudes and rates (the scenarios use 0.9-1.2);
`dataset.intensity`, this by default."""

WORLD_ROW_SPACING = 35.0
"""m between rows of the starting grid (`dataset.row_spacing`, this by default)."""


def _world_config(spec: DatasetSpec):
    """`spec.world`'s config (the shipped default world for ""), sized to the spec."""
    return dataclasses.replace(spec.world_config(), max_vehicles=spec.num_vehicles + 1)


def _world_roads():
    from cidjax.road import make_road

    roads = [
        make_road(
            n,
            lane_width=WORLD_ROAD["lane_width"],
            length=WORLD_ROAD["length"],
            speed_limit=WORLD_ROAD["speed_limit"],
        )
        for n in WORLD_ROAD["num_lanes"]
    ]
    return jax.tree.map(lambda *a: jnp.stack(a), *roads)


def _world_scenario(key, styles, roads, spec: DatasetSpec):
    """Initial conditions: ego (slot 0) behind, exo drivers on a staggered grid."""
    from cidjax.world.types import ScenarioParams

    n = styles.shape[0]
    k_road, k_x, k_v, k_d, k_i = jax.random.split(key, 5)
    pick = jax.random.randint(k_road, (), 0, len(WORLD_ROAD["num_lanes"]))
    road = jax.tree.map(lambda a: a[pick], roads)
    i = jnp.arange(n)
    lane = i % road.num_lanes
    row = i // road.num_lanes
    x = 40.0 + row * spec.row_spacing + 8.0 * lane + jax.random.uniform(k_x, (n,), maxval=15.0)
    y = (lane + 0.5) * road.lane_width
    lo, hi = spec.desired_speed
    desired = jax.random.uniform(k_d, (n,), minval=lo, maxval=hi)
    speed = desired * jax.random.uniform(k_v, (n,), minval=0.6, maxval=1.0)
    lo, hi = spec.intensity
    intensity = jax.random.uniform(k_i, (n,), minval=lo, maxval=hi)
    style = jnp.concatenate([jnp.zeros((1,), jnp.int32), styles.astype(jnp.int32)])
    v = n + 1
    return ScenarioParams(
        road=road,
        x=jnp.concatenate([jnp.array([5.0]), x]),
        y=jnp.concatenate([0.5 * road.lane_width[None], y]),
        speed=jnp.concatenate([jnp.array([10.0]), speed]),
        length=jnp.full((v,), 4.5),
        width=jnp.full((v,), 1.8),
        valid=jnp.ones((v,), bool),
        style=style,
        style_after=style,
        switch_time_s=jnp.full((v,), jnp.inf),
        desired_speed=jnp.concatenate([jnp.full((1,), jnp.nan), desired]),
        intensity=jnp.concatenate([jnp.ones((1,)), intensity]),
        keeps_lane=jnp.zeros((v,), bool),
    )


def _world_records(spec: DatasetSpec, keys, styles):
    """`cidjax.world` rollouts (lane-keeping ego, `rollout_batch`), ego excluded."""
    from cidjax.world import rollout_batch

    roads = _world_roads()
    scen_keys = jax.vmap(lambda k: jax.random.fold_in(k, 7))(keys)
    scenarios = jax.jit(jax.vmap(lambda k, s: _world_scenario(k, s, roads, spec)))(
        scen_keys, styles
    )
    records = rollout_batch(keys, scenarios, _world_config(spec), num_steps=spec.episode_steps - 1)
    exo = np.ones((spec.num_vehicles + 1,), bool)
    exo[0] = False
    return records, exo


DATASET_VERSION = 4
"""Bumped whenever the window extraction changes, so stale caches are not reused."""


def cache_key(spec: DatasetSpec) -> str:
    """Spec hash and format version, plus the world config's hash for world data (the
    content of `spec.world`'s file, so an edited world file is a new dataset)."""
    if spec.generator != "world":
        return f"{spec.key()}-v{DATASET_VERSION}"
    import hashlib
    import json

    from cidjax.world.config import world_config_to_dict

    blob = json.dumps(world_config_to_dict(_world_config(spec)), sort_keys=True) + json.dumps(
        [WORLD_ROAD, WORLD_DESIRED_SPEED, WORLD_INTENSITY], sort_keys=True
    )
    return f"{spec.key()}-v{DATASET_VERSION}-{hashlib.sha256(blob.encode()).hexdigest()[:8]}"


def _split_of_episodes(spec: DatasetSpec) -> np.ndarray:
    """`int32[E]` split index (0 train, 1 val, 2 test) of each episode; each split non-empty."""
    e = spec.num_episodes
    n_val = max(1, round(spec.split[1] * e))
    n_test = max(1, round(spec.split[2] * e))
    n_train = e - n_val - n_test
    if n_train < 1:
        raise ValueError(f"dataset.split {list(spec.split)} leaves no training episode of {e}")
    order = np.random.default_rng(spec.seed + 1).permutation(e)
    split = np.empty(e, np.int32)
    split[order[:n_train]] = 0
    split[order[n_train : n_train + n_val]] = 1
    split[order[n_train + n_val :]] = 2
    return split


def rebalance(labels: np.ndarray, balance, seed: int) -> np.ndarray:
    """`bool[N]` subsample with class fractions `balance` (largest such subset).

    A class without any window is left out (the other fractions keep their ratios);
    `WindowSet.task_arrays("intent")` then refuses the split.
    """
    balance = np.asarray(balance, np.float64)
    counts = np.bincount(labels, minlength=balance.size).astype(np.float64)
    wanted = (balance > 0) & (counts > 0)
    if not np.any(wanted):
        return np.zeros(labels.shape, bool)
    total = np.min(counts[wanted] / balance[wanted])
    target = np.where(wanted, np.floor(balance * total), 0).astype(int)
    rng = np.random.default_rng(seed)
    keep = np.zeros(labels.shape, bool)
    for c in range(balance.size):
        idx = np.flatnonzero(labels == c)
        keep[rng.choice(idx, size=target[c], replace=False)] = True
    return keep


def build_splits(records, exo_mask: np.ndarray, spec: DatasetSpec) -> DatasetSplits:
    """Windows of batched records `[E, T, V]`, split by episode."""
    keys = jax.random.split(jax.random.key(spec.seed + 2), spec.num_episodes)
    fn = jax.jit(jax.vmap(lambda r, k: episode_windows(r, k, spec.noise_std, spec.window_steps)))
    windows, valid, intent, style, settling = (np.asarray(a) for a in fn(records, keys))
    e, n, v = valid.shape
    ep, tw, veh = np.meshgrid(np.arange(e), np.arange(n), np.arange(v), indexing="ij")
    mask = valid & exo_mask[None, None, :] & (tw % spec.window_stride == 0)
    episode_split = _split_of_episodes(spec)
    out = {}
    for i, name in enumerate(SPLITS):
        m = mask & (episode_split[ep] == i)
        labels = intent[m].astype(np.int32)
        usable = ~settling[m]
        keep = np.zeros(labels.shape, bool)
        keep[usable] = rebalance(labels[usable], spec.intent_balance, spec.seed + 3 + i)
        out[name] = WindowSet(
            windows=windows[m].astype(np.float32),
            intent=labels,
            style=style[m].astype(np.int32),
            episode=ep[m].astype(np.int32),
            vehicle=veh[m].astype(np.int32),
            t_end=(tw[m] + spec.window_steps).astype(np.int32),
            intent_keep=keep,
        )
    return DatasetSplits(**out)


def _save(splits: DatasetSplits, path: Path) -> None:
    arrays = {}
    for name in SPLITS:
        for field in dataclasses.fields(WindowSet):
            arrays[f"{name}.{field.name}"] = getattr(splits.split(name), field.name)
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


def _load(path: Path) -> DatasetSplits:
    with np.load(path) as data:
        return DatasetSplits(
            **{
                name: WindowSet(
                    **{f.name: data[f"{name}.{f.name}"] for f in dataclasses.fields(WindowSet)}
                )
                for name in SPLITS
            }
        )


def load_dataset(
    spec: DatasetSpec, cache_dir: str | Path | None = None, *, use_cache: bool = True
) -> DatasetSplits:
    """The dataset of `spec`, from the cache if present, else generated (and cached)."""
    path = Path(cache_dir or default_cache_dir()) / f"{cache_key(spec)}.npz"
    if use_cache and path.is_file():
        return _load(path)
    records, exo_mask = generate_records(spec)
    splits = build_splits(records, exo_mask, spec)
    if use_cache:
        _save(splits, path)
    return splits


def class_counts(labels: np.ndarray, task: str) -> list[int]:
    """Samples per class (`[3]` intents or `[4]` styles)."""
    return np.bincount(labels, minlength=NUM_INTENTS if task == "intent" else NUM_STYLES).tolist()
