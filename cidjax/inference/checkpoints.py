"""Checkpoints: Orbax for training runs, one small `.npz` per trained classifier.

- `TrainCheckpoints`: an Orbax `CheckpointManager` over `{leaves, epoch}`, where the
  leaves are those of `nnx.state((model, optimizer))` (same config => same tree, which
  the run fingerprint guarantees).
- `export_classifier` / `load_classifier`: a self-contained `classifier.npz` with the
  model config, weights and normalisation (keyed by pytree path), the Laplace-smoothed
  prior of the classifier's training-set predictions (Bayes filter) and the filter's
  forgetting factor. Shipped weights are such files (`cidjax/inference/weights/`).
"""

from __future__ import annotations

import dataclasses
import json
import zipfile
from pathlib import Path

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from flax import nnx

from cidjax.errors import UserError, UserFileNotFoundError
from cidjax.inference.models import ModelConfig, check_windows, make_model
from cidjax.io import atomic_path

WEIGHTS_DIR = Path(__file__).parent / "weights"
"""Shipped classifiers: `intent.npz`, `style.npz`."""


class TrainCheckpoints:
    """Per-epoch Orbax checkpoints of a training state (keeps the last `keep`)."""

    def __init__(self, directory: str | Path, keep: int = 2):
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
        self.directory = Path(directory).absolute()
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, epoch: int, state) -> None:
        leaves = jax.tree.leaves(state)
        item = {"leaves": leaves, "epoch": np.int64(epoch)}
        self._manager.save(epoch, args=ocp.args.StandardSave(item))
        self._manager.wait_until_finished()

    def restore_latest(self, like_state):
        """`(state, epoch)` of the latest checkpoint, or None; `like_state` gives the tree."""
        step = self._manager.latest_step()
        if step is None:
            return None
        leaves, treedef = jax.tree.flatten(like_state)
        abstract = {
            "leaves": [jax.ShapeDtypeStruct(np.shape(x), np.asarray(x).dtype) for x in leaves],
            "epoch": jax.ShapeDtypeStruct((), np.int64),
        }
        try:
            item = self._manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as error:  # Orbax / TensorStore raise many kinds on a bad file
            raise UserError(
                f"checkpoint {self.directory / str(step)} cannot be read (truncated or "
                f"corrupted: {type(error).__name__}: {str(error)[:200]}); delete that folder "
                "to resume from the previous checkpoint, or use a fresh --workdir"
            ) from None
        state = jax.tree.unflatten(treedef, [jnp.asarray(x) for x in item["leaves"]])
        return state, int(item["epoch"])

    def close(self) -> None:
        self._manager.close()


def _flat_pure(state) -> dict[str, np.ndarray]:
    pure = nnx.to_pure_dict(state)
    flat, _ = jax.tree_util.tree_flatten_with_path(pure)
    return {"param" + jax.tree_util.keystr(path): np.asarray(v) for path, v in flat}


@flax.struct.dataclass
class Classifier:
    """A trained classifier as a pytree (jit/vmap friendly).

    Attributes:
      graphdef: static `nnx.GraphDef` of the `LSTMClassifier`.
      state: its `nnx.State` (weights + normalisation).
      prior: `f32[C]` Laplace-smoothed class prior of its training-set predictions.
      forgetting: `f32[]` Bayes-filter forgetting factor (1 = paper's eq. 1).
      task: "intent" or "style" (static).
      window_steps: W, feature steps of 0.25 s per input window (static; the paper's 4).
    """

    graphdef: nnx.GraphDef = flax.struct.field(pytree_node=False)
    state: nnx.State
    prior: jax.Array
    forgetting: jax.Array
    task: str = flax.struct.field(pytree_node=False, default="style")
    window_steps: int = flax.struct.field(pytree_node=False, default=4)

    def __reduce__(self):
        """Pickle as the model config and host weights (the graph definition holds
        functions that do not pickle): how a classifier reaches worker processes."""
        config = dataclasses.asdict(nnx.merge(self.graphdef, self.state).config)
        arrays = _flat_pure(self.state)
        prior = np.asarray(self.prior)
        return _unpickle_classifier, (config, arrays, prior, float(self.forgetting), self.task)

    @property
    def num_features(self) -> int:
        return 5 if self.task == "intent" else 3

    def probs(self, windows: jax.Array) -> jax.Array:
        """Class probabilities `f32[B, C]` of windows `f32[B, W, F]` (call under jit)."""
        check_windows(windows, self.num_features, self.window_steps)
        # Fresh leaves, so that a Classifier closed over by a jitted function merges too.
        model = nnx.merge(self.graphdef, jax.tree.map(jnp.asarray, self.state))
        return jax.nn.softmax(model(windows), axis=-1)


def export_classifier(
    path: str | Path, model, *, task: str, prior, forgetting: float, fingerprint: str = ""
) -> None:
    """Write `model` and its filter settings to a self-contained `.npz` (atomic)."""
    path = Path(path)
    model_meta = dataclasses.asdict(model.config)
    if not model_meta["deltas"]:  # the paper-input model's file is as before the option
        model_meta.pop("deltas")
    if model_meta["window_steps"] == 4:  # likewise for the paper's 1 s window
        model_meta.pop("window_steps")
    meta = {
        "task": task,
        "model": model_meta,
        "forgetting": float(forgetting),
        "fingerprint": fingerprint,
    }
    arrays = _flat_pure(nnx.state(model))
    arrays["prior"] = np.asarray(prior, np.float32)
    arrays["meta"] = np.asarray(json.dumps(meta))
    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


def load_classifier(path: str | Path) -> Classifier:
    """Read a classifier written by `export_classifier` (or a training workdir holding one).

    Raises FileNotFoundError if there is no checkpoint, ValueError if the file is not one.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "classifier.npz"
    if not path.is_file():
        raise UserFileNotFoundError(
            f"classifier checkpoint not found: {path} (train one with `cidjax train CONFIG`)"
        )
    try:
        with path.open("rb") as handle, np.load(handle) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
        prior = arrays.pop("prior")
        model = make_model(ModelConfig(**meta["model"]), seed=0)
    except (zipfile.BadZipFile, EOFError) as error:
        raise UserError(
            f"{path} is not a cidjax classifier file (truncated or corrupted: {error}); "
            "export it again with `cidjax train CONFIG --export FILE.npz`"
        ) from None
    except (KeyError, ValueError, TypeError, OSError) as error:
        raise UserError(f"{path} is not a cidjax classifier file: {error}") from None
    return _assemble(model, arrays, prior, meta["forgetting"], meta["task"], str(path))


def _assemble(model, arrays: dict, prior, forgetting: float, task: str, where: str) -> Classifier:
    """A `Classifier` of the fresh `model` given its weights `arrays` (`_flat_pure`
    names), checked against the model's own (`where` names the source in errors)."""
    expected = _flat_pure(nnx.state(model))
    if set(expected) != set(arrays):
        missing = sorted(set(expected) ^ set(arrays))
        raise UserError(f"{where}: weights do not match the model config (keys {missing[:3]})")
    pure = nnx.to_pure_dict(nnx.state(model))
    flat, treedef = jax.tree_util.tree_flatten_with_path(pure)
    leaves = []
    for key_path, like in flat:
        value = arrays["param" + jax.tree_util.keystr(key_path)]
        if value.shape != np.shape(like):
            raise UserError(f"{where}: weight {jax.tree_util.keystr(key_path)} has wrong shape")
        leaves.append(jnp.asarray(value))
    state = nnx.state(model)
    nnx.replace_by_pure_dict(state, jax.tree.unflatten(treedef, leaves))
    nnx.update(model, state)
    graphdef, state = nnx.split(model)
    return Classifier(
        graphdef=graphdef,
        state=state,
        prior=jnp.asarray(prior, jnp.float32),
        forgetting=jnp.float32(forgetting),
        task=task,
        window_steps=model.config.window_steps,
    )


def _unpickle_classifier(model_config: dict, arrays: dict, prior, forgetting, task) -> Classifier:
    model = make_model(ModelConfig(**model_config), seed=0)
    return _assemble(model, arrays, prior, forgetting, task, "a pickled classifier")
