"""Functional, jit-compiled training of one LSTM classifier from a `TrainConfig`.

`train_and_evaluate(config, workdir)`:
1. loads (or generates and caches) the dataset of `config.dataset`;
2. fits the input normalisation on the training windows, builds model + optimiser;
3. runs `config.epochs` epochs; one epoch is ONE jitted call (a `lax.scan` over
   shuffled mini-batches; the order is `fold_in(seed, epoch)`, so an epoch gives the same
   numbers whether or not the run was interrupted before it);
4. after each epoch: validation metrics, `workdir/metrics.json` (atomic), then an Orbax
   checkpoint `{state, epoch}` (`workdir/checkpoints`, CheckpointManager);
5. at the end: test metrics and `workdir/classifier.npz` (weights + normalisation +
   Laplace prior of the training-set predictions; what `load_classifier` reads).

Re-running on the same workdir resumes after the last checkpointed epoch; a workdir of
a different config (other fingerprint) is refused with `ValueError`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import nnx

from cidjax.inference import checkpoints, datasets, metrics
from cidjax.inference.bayes_filter import laplace_prior
from cidjax.inference.config import TrainConfig
from cidjax.inference.models import LSTMClassifier, ModelConfig, make_model
from cidjax.io import atomic_write_json


def model_config(config: TrainConfig) -> ModelConfig:
    return ModelConfig(
        num_features=config.num_features,
        num_classes=config.num_classes,
        hidden=config.model.hidden,
        num_layers=config.model.num_layers,
        head=config.model.head,
        deltas=config.model.deltas,
        window_steps=config.dataset.window_steps,
    )


def make_optimizer(config: TrainConfig, steps_per_epoch: int) -> optax.GradientTransformation:
    """Optax chain: gradient clipping, then the optimiser with its LR schedule (per step)."""
    opt = config.optimizer
    total = max(1, config.epochs * steps_per_epoch)
    if opt.schedule == "constant":
        lr = opt.learning_rate
    elif opt.schedule == "cosine":
        lr = optax.cosine_decay_schedule(opt.learning_rate, total, alpha=0.05)
    else:
        warm = min(total - 1, opt.warmup_epochs * steps_per_epoch)
        lr = optax.warmup_cosine_decay_schedule(
            0.0, opt.learning_rate, max(1, warm), total, end_value=0.05 * opt.learning_rate
        )
    if opt.name == "adam":
        core = optax.adam(lr)
    elif opt.name == "adamw":
        core = optax.adamw(lr, weight_decay=opt.weight_decay)
    else:
        core = optax.sgd(lr, momentum=0.9)
    parts = [optax.clip_by_global_norm(opt.grad_clip)] if opt.grad_clip > 0 else []
    return optax.chain(*parts, core)


def _loss(model: LSTMClassifier, x, y):
    logits = model(x)
    loss = optax.softmax_cross_entropy_with_integer_labels(logits, y).mean()
    return loss, logits


def make_epoch_fn(graphdef, batch_size: int):
    """Jitted `(state, X, Y, key) -> (state, mean loss, accuracy)` over one shuffled epoch."""

    @jax.jit
    def epoch(state, x_all, y_all, key):
        n = x_all.shape[0]
        nb = n // batch_size
        perm = jax.random.permutation(key, n)[: nb * batch_size].reshape(nb, batch_size)

        def step(state, idx):
            model, optimizer = nnx.merge(graphdef, state)
            grad_fn = nnx.value_and_grad(_loss, has_aux=True)
            (loss, logits), grads = grad_fn(model, x_all[idx], y_all[idx])
            optimizer.update(model, grads)
            acc = jnp.mean(jnp.argmax(logits, -1) == y_all[idx])
            return nnx.state((model, optimizer)), (loss, acc)

        state, (losses, accs) = jax.lax.scan(step, state, perm)
        return state, losses.mean(), accs.mean()

    return epoch


def make_eval_fn(graphdef):
    """Jitted `(state, X, Y) -> (loss, logits)` (whole array at once)."""

    @jax.jit
    def evaluate(state, x, y):
        model, _ = nnx.merge(graphdef, state)
        loss, logits = _loss(model, x, y)
        return loss, logits

    return evaluate


def _write_json(path: Path, data) -> None:
    atomic_write_json(path, data, sort_keys=False)


def _predict_in_chunks(evaluate, state, x, y, chunk: int = 65536):
    losses, logits = [], []
    for i in range(0, x.shape[0], chunk):
        loss, lg = evaluate(state, jnp.asarray(x[i : i + chunk]), jnp.asarray(y[i : i + chunk]))
        losses.append(float(loss) * min(chunk, x.shape[0] - i))
        logits.append(np.asarray(lg))
    return sum(losses) / max(1, x.shape[0]), np.concatenate(logits)


def train_and_evaluate(
    config: TrainConfig,
    workdir: str | Path,
    *,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    epoch_callback: Callable[[int, dict], None] | None = None,
) -> dict:
    """Train (or resume) the classifier of `config` in `workdir`; returns the metrics dict.

    `epoch_callback(epoch, epoch_metrics)` runs after each epoch is checkpointed (tests
    use it to interrupt a run).
    """
    from tqdm.auto import tqdm

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    metrics_path = workdir / "metrics.json"
    fingerprint = config.fingerprint()
    previous = json.loads(metrics_path.read_text()) if metrics_path.is_file() else None
    if previous is not None and previous.get("fingerprint") != fingerprint:
        raise ValueError(
            f"workdir {workdir} holds a run of another config (fingerprint "
            f"{previous.get('fingerprint')} != {fingerprint}); use a fresh --workdir"
        )

    data = datasets.load_dataset(config.dataset, cache_dir)
    x_train, y_train = data.train.task_arrays(config.task)
    x_val, y_val = data.val.task_arrays(config.task)
    x_test, y_test = data.test.task_arrays(config.task)
    if x_train.shape[0] < config.batch_size:
        raise ValueError(
            f"batch_size {config.batch_size} exceeds the {x_train.shape[0]} training windows"
        )
    steps_per_epoch = x_train.shape[0] // config.batch_size

    model = make_model(model_config(config), config.seed)
    model.fit_normalisation(x_train)
    optimizer = nnx.Optimizer(model, make_optimizer(config, steps_per_epoch), wrt=nnx.Param)
    graphdef, state = nnx.split((model, optimizer))

    manager = checkpoints.TrainCheckpoints(workdir / "checkpoints", config.keep_checkpoints)
    start_epoch = 0
    history: list[dict] = []
    restored = manager.restore_latest(state)
    if restored is not None:
        state, start_epoch = restored
        history = [h for h in (previous or {}).get("epochs", []) if h["epoch"] <= start_epoch]

    epoch_fn = make_epoch_fn(graphdef, config.batch_size)
    eval_fn = make_eval_fn(graphdef)
    xj, yj = jnp.asarray(x_train), jnp.asarray(y_train)
    base_key = jax.random.key(config.seed)
    record = {
        "task": config.task,
        "fingerprint": fingerprint,
        "config": config.to_dict(),
        "num_windows": {
            "train": int(x_train.shape[0]),
            "val": int(x_val.shape[0]),
            "test": int(x_test.shape[0]),
        },
        "class_counts_train": datasets.class_counts(y_train, config.task),
        "resumed_from_epoch": start_epoch,
        "epochs": history,
    }
    bar = tqdm(
        range(start_epoch + 1, config.epochs + 1),
        desc=f"train {config.task}",
        unit="epoch",
        disable=not progress,
        initial=start_epoch,
        total=config.epochs,
    )
    for epoch in bar:
        t0 = time.perf_counter()
        state, loss, acc = epoch_fn(state, xj, yj, jax.random.fold_in(base_key, epoch))
        val_loss, val_logits = _predict_in_chunks(eval_fn, state, x_val, y_val)
        val = metrics.classification_report(y_val, val_logits.argmax(-1), config.num_classes)
        row = {
            "epoch": epoch,
            "train_loss": float(loss),
            "train_accuracy": float(acc),
            "val_loss": float(val_loss),
            "val_accuracy": val["accuracy"],
            "val_f1": val["f1"],
            "seconds": time.perf_counter() - t0,
        }
        history.append(row)
        # metrics.json first, then the checkpoint: a run killed between the two resumes
        # from the previous checkpoint, reruns this epoch and rewrites the same row (a
        # checkpoint without its row would leave the row out of the final metrics).
        record["epochs"] = history
        _write_json(metrics_path, record)
        manager.save(epoch, state)
        bar.set_postfix(
            loss=f"{row['train_loss']:.3f}",
            val_acc=f"{row['val_accuracy']:.3f}",
            val_f1=f"{row['val_f1']:.3f}",
        )
        if epoch_callback is not None:
            epoch_callback(epoch, row)
    bar.close()
    manager.close()

    _, test_logits = _predict_in_chunks(eval_fn, state, x_test, y_test)
    record["test"] = metrics.classification_report(
        y_test, test_logits.argmax(-1), config.num_classes
    )
    _, train_logits = _predict_in_chunks(eval_fn, state, x_train, y_train)
    pred_counts = np.bincount(train_logits.argmax(-1), minlength=config.num_classes)
    prior = laplace_prior(pred_counts)
    record["prediction_prior"] = prior.tolist()
    model, _ = nnx.merge(graphdef, state)
    checkpoints.export_classifier(
        workdir / "classifier.npz",
        model,
        task=config.task,
        prior=prior,
        forgetting=config.filter_forgetting,
        fingerprint=fingerprint,
    )
    _write_json(metrics_path, record)
    return record
