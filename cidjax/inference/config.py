"""Training configuration: frozen dataclasses read strictly from YAML.

A config file has the keys of `TrainConfig`; nested sections (`model`, `optimizer`,
`dataset`) have the keys of their dataclasses. An unknown key, a missing required key
or a value of the wrong type raises `ValueError` naming the dotted key
(e.g. `optimizer.learning_rate`) and what is allowed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from pathlib import Path

import yaml

from cidjax.errors import UserError, UserFileNotFoundError

TASKS = ("intent", "style")
OPTIMIZERS = ("adam", "adamw", "sgd")
SCHEDULES = ("constant", "cosine", "warmup_cosine")
GENERATORS = ("world", "synthetic")


def _choice(name, value, allowed):
    if value not in allowed:
        raise UserError(f"{name} must be one of {list(allowed)}; got {value!r}")


def _positive(name, value):
    if not value > 0:
        raise UserError(f"{name} must be > 0; got {value!r}")


def _fractions(name, value, n):
    if len(value) != n or min(value) < 0 or abs(sum(value) - 1.0) > 1e-6:
        raise UserError(f"{name} must be {n} fractions >= 0 summing to 1; got {list(value)}")


@dataclasses.dataclass(frozen=True)
class ModelSection:
    """Classifier size and input options (see `models.ModelConfig`)."""

    hidden: int = 32
    num_layers: int = 1
    head: int = 32
    deltas: bool = False


@dataclasses.dataclass(frozen=True)
class OptimizerSection:
    """Optax optimiser and learning-rate schedule (per optimiser step)."""

    name: str = "adam"
    learning_rate: float = 3e-3
    weight_decay: float = 0.0
    schedule: str = "cosine"
    warmup_epochs: int = 0
    grad_clip: float = 1.0

    def __post_init__(self):
        _choice("optimizer.name", self.name, OPTIMIZERS)
        _choice("optimizer.schedule", self.schedule, SCHEDULES)
        _positive("optimizer.learning_rate", self.learning_rate)
        if self.weight_decay < 0 or self.grad_clip < 0 or self.warmup_epochs < 0:
            raise UserError(
                "optimizer.weight_decay, optimizer.grad_clip and optimizer.warmup_epochs "
                "must be >= 0"
            )


@dataclasses.dataclass(frozen=True)
class DatasetSpec:
    """Which labelled windows to generate; the cache key is a hash of this spec.

    Attributes:
      generator: "world" (cidjax.world rollouts) or "synthetic" (the self-contained
        kinematic generator of `cidjax.inference.synthetic`, used by tests).
      num_episodes: episodes in total, split by episode into train/val/test.
      episode_steps: steps of 0.25 s per episode.
      num_vehicles: exo-vehicles per episode.
      style_balance: fraction of drivers per style (NORMAL, LON, LAT, BOTH); sums to 1.
      intent_balance: fraction of windows per intent (KEEP, LEFT, RIGHT) after class
        rebalancing by subsampling; sums to 1.
      split: fractions of episodes for train / val / test; sums to 1.
      noise_std: observation noise std on (x, y) positions (m).
      window_stride: keep every n-th window of a track.
      seed: generation seed.
      world: path of the world config YAML of the "world" generator (a relative path is
        taken from the current folder, like the evaluation config's `world` and
        `cidjax evaluate --world`); "" (the default) is the shipped
        `configs/world/default.yaml`. The cache key hashes the file's content.
      desired_speed: `[lo, hi]` m/s, every exo driver's desired speed (uniform).
      intensity: `[lo, hi]`, the erratic drivers' intensity (uniform).
      row_spacing: m between the rows of the exo drivers' starting grid (density).
      window_steps: W, feature steps of 0.25 s per window (the paper's 4 = 1 s; >= 2).
        The trained classifier records it and the agent keeps W + 1 poses for it.
    `world`, `desired_speed`, `intensity` and `row_spacing` apply to the "world"
    generator only. These four and `window_steps` are left out of `key()` and of
    `TrainConfig.fingerprint()` at their defaults, so configs written before they
    existed keep their cache files and fingerprints.
    """

    generator: str = "world"
    num_episodes: int = 400
    episode_steps: int = 80
    num_vehicles: int = 8
    style_balance: tuple[float, ...] = (0.25, 0.25, 0.25, 0.25)
    intent_balance: tuple[float, ...] = (0.34, 0.33, 0.33)
    split: tuple[float, ...] = (0.8, 0.1, 0.1)
    noise_std: tuple[float, ...] = (0.0, 0.0)
    window_stride: int = 1
    seed: int = 0
    world: str = ""
    desired_speed: tuple[float, ...] = (4.0, 14.0)
    intensity: tuple[float, ...] = (0.8, 1.2)
    row_spacing: float = 35.0
    window_steps: int = 4

    def __post_init__(self):
        _choice("dataset.generator", self.generator, GENERATORS)
        _range("dataset.desired_speed", self.desired_speed, "m/s")
        _range("dataset.intensity", self.intensity, "")
        if not self.row_spacing >= MIN_ROW_SPACING:
            raise UserError(
                f"dataset.row_spacing must be >= {MIN_ROW_SPACING:g} m (the starting grid's "
                f"jitter is 15 m and a car 4.5 m long); got {self.row_spacing!r}"
            )
        if self.generator != "world":
            changed = [n for n, v in _world_only_defaults().items() if getattr(self, n) != v]
            if changed:
                raise UserError(
                    f"dataset.{changed[0]} applies to generator: world only; got generator: "
                    f"{self.generator}"
                )
        if self.world:
            self.world_config()  # a missing or invalid file is refused now, naming the key
        for name in ("num_episodes", "episode_steps", "num_vehicles", "window_stride"):
            _positive(f"dataset.{name}", getattr(self, name))
        if self.num_episodes < 3:
            raise UserError(
                f"dataset.num_episodes must be >= 3 (one per split); got {self.num_episodes}"
            )
        if isinstance(self.window_steps, bool) or not self.window_steps >= 2:
            raise UserError(
                f"dataset.window_steps must be an integer >= 2 (feature steps of 0.25 s per "
                f"window; the paper's is 4 = 1 s); got {self.window_steps!r}"
            )
        if self.episode_steps < max(6, self.window_steps + 2):
            raise UserError(
                f"dataset.episode_steps must be >= {max(6, self.window_steps + 2)} (windows of "
                f"{self.window_steps} steps); got {self.episode_steps}"
            )
        _fractions("dataset.style_balance", self.style_balance, 4)
        _fractions("dataset.intent_balance", self.intent_balance, 3)
        _fractions("dataset.split", self.split, 3)
        if len(self.noise_std) != 2 or min(self.noise_std) < 0:
            raise UserError(
                f"dataset.noise_std must be [std_x, std_y] >= 0 (m); got {self.noise_std}"
            )

    def world_config(self):
        """The `WorldConfig` of `world` (the shipped default for "")."""
        from cidjax.world.config import default_world_config, load_world_config

        if not self.world:
            return default_world_config()
        try:
            return load_world_config(self.world)
        except UserError as error:
            raise type(error)(f"dataset.world {self.world!r}: {error}") from None

    def to_key_dict(self) -> dict:
        """`asdict(self)` without the world-generator keys that are at their defaults."""
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        for name, value in _keyless_defaults().items():
            if d[name] == json.loads(json.dumps(value)):
                d.pop(name)
        return d

    def key(self) -> str:
        """Stable hash of the spec (cache file name)."""
        blob = json.dumps(self.to_key_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


MIN_ROW_SPACING = 20.0
"""m: below it, two drivers of one lane could start overlapping."""


def _range(name, value, unit):
    if len(value) != 2 or not 0 < value[0] <= value[1]:
        unit = f" {unit}" if unit else ""
        raise UserError(f"{name} must be [lo, hi] with 0 < lo <= hi{unit}; got {list(value)}")


_WORLD_ONLY = ("world", "desired_speed", "intensity", "row_spacing")


def _world_only_defaults() -> dict:
    return {f.name: f.default for f in dataclasses.fields(DatasetSpec) if f.name in _WORLD_ONLY}


def _keyless_defaults() -> dict:
    """Keys left out of the cache key and fingerprint at their defaults."""
    return {**_world_only_defaults(), "window_steps": 4}


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run of one classifier.

    Attributes:
      task: "intent" (3 classes, 5 features) or "style" (4 classes, 3 features).
      seed: model initialisation and data-order seed.
      epochs: passes over the training windows.
      batch_size: windows per optimiser step.
      model, optimizer, dataset: sections.
      filter_forgetting: Bayes-filter forgetting factor stored with the weights (style).
      keep_checkpoints: Orbax checkpoints kept in the workdir.
    """

    task: str
    seed: int = 0
    epochs: int = 10
    batch_size: int = 256
    model: ModelSection = ModelSection()
    optimizer: OptimizerSection = OptimizerSection()
    dataset: DatasetSpec = DatasetSpec()
    filter_forgetting: float = 0.8
    keep_checkpoints: int = 2

    def __post_init__(self):
        _choice("task", self.task, TASKS)
        _positive("epochs", self.epochs)
        _positive("batch_size", self.batch_size)
        _positive("keep_checkpoints", self.keep_checkpoints)
        if not 0.0 < self.filter_forgetting <= 1.0:
            raise UserError(f"filter_forgetting must be in (0, 1]; got {self.filter_forgetting}")

    @property
    def num_classes(self) -> int:
        return 3 if self.task == "intent" else 4

    @property
    def num_features(self) -> int:
        return 5 if self.task == "intent" else 3

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def fingerprint(self) -> str:
        """Hash of everything that changes the result (resume refuses another config)."""
        d = self.to_dict()
        d.pop("epochs")
        d.pop("keep_checkpoints")
        d["dataset"] = self.dataset.to_key_dict()
        if "world" in d["dataset"]:  # the world's content, not how its path is spelled
            world = self.dataset.world_config()
            from cidjax.world.config import world_config_to_dict

            blob = json.dumps(world_config_to_dict(world), sort_keys=True).encode()
            d["dataset"]["world"] = hashlib.sha256(blob).hexdigest()[:16]
        if not d["model"]["deltas"]:  # runs from before the option keep their fingerprint
            d["model"].pop("deltas")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _convert(name: str, tp, value):
    """Check/convert one YAML value to the annotated type, naming the key on error."""
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise UserError(f"{name} must be a mapping of {tp.__name__} keys; got {value!r}")
        return from_dict(tp, value, prefix=f"{name}.")
    origin = typing.get_origin(tp)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise UserError(f"{name} must be a list of numbers; got {value!r}")
        return tuple(_convert(f"{name}[{i}]", float, v) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{name} must be true/false; got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{name} must be an integer; got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{name} must be a number; got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{name} must be a string; got {value!r}")
        return value
    raise TypeError(f"unsupported config type {tp} for {name}")


def from_dict(cls, data: dict, prefix: str = ""):
    """Build dataclass `cls` from a mapping, strictly (unknown key / wrong type -> ValueError)."""
    if not isinstance(data, dict):
        raise UserError(f"{prefix or 'config'} must be a mapping; got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise UserError(
            f"unknown config key {prefix}{unknown[0]!s}; allowed keys: {sorted(fields)}"
        )
    kwargs = {}
    for name, field in fields.items():
        if name not in data:
            no_default = (
                field.default is dataclasses.MISSING
                and field.default_factory is dataclasses.MISSING
            )
            if no_default:
                raise UserError(f"missing required config key {prefix}{name}")
            continue
        kwargs[name] = _convert(f"{prefix}{name}", hints[name], data[name])
    return cls(**kwargs)


def load_config(path: str | Path) -> TrainConfig:
    """Read a `TrainConfig` from a YAML file (FileNotFoundError / ValueError on bad input)."""
    path = Path(path)
    if not path.is_file():
        raise UserFileNotFoundError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise UserError(f"config {path} is not valid YAML: {error}") from None
    return from_dict(TrainConfig, data or {})
