"""Where an evaluation's episodes run: in this process, in local worker processes, or on
a Ray cluster, with the same episode records whichever.

An evaluation is cut into tasks: `settings.batch_size` pending episodes of one planner.
A task's records depend only on the run's settings and its episodes (see
`runner.run_episodes`), so tasks may run anywhere, in any order; the caller stores each
task's records as it finishes, and a rerun resumes from the store whatever ran before.

Executors (`ExecutorSpec.kind`):

- "serial": in this process, one task after another.
- "local": one worker process per available core (`os.sched_getaffinity`), each pinned
  to its own core with XLA's multi-threading off, sharing the persistent compilation
  cache (`cidjax.compile_cache`).
- "ray": one Ray actor per worker (`ray.init()` locally, or `address` of a cluster; the
  extra `ray`).

Compiling is the largest cost of a short run (a CID program takes minutes on a CPU),
so the scheduler gives an idle worker a task of a program it has already compiled; else
one of a program no worker has started; else it compiles one that others hold only when
the work left on it, shared among its holders, takes longer than the compile did
(`_choose_task`). The CID family (cid, cid-despot, pessimistic, optimistic) is one
program (`runner.chunk_program`).
"""

from __future__ import annotations

import collections
import dataclasses
import os
import pickle
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from cidjax.errors import UserError

EXECUTORS = ("serial", "local", "ray")
"""`ExecutorSpec.kind` values (`cidjax evaluate --executor`)."""

XLA_ONE_CORE_FLAG = "--xla_cpu_multi_thread_eigen=false"
"""XLA flag of a worker that has one core to itself."""

WORKER_HINT = (
    " (finished episodes are stored; workers know only the planners that cidjax and the "
    "plugins register: a planner registered in this process alone needs "
    "ExecutorSpec(plugins=...) / --plugin, or the serial executor)"
)


@dataclasses.dataclass(frozen=True)
class ExecutorSpec:
    """How to run an evaluation's tasks.

    Attributes:
      kind: one of `EXECUTORS`.
      workers: worker processes or actors (0: one per available core for "local", one
        per CPU of the cluster for "ray"); ignored by "serial".
      address: "ray" only: the address of a running cluster (`ray.init(address=...)`);
        None starts a local Ray instance with `workers` CPUs.
      plugins: modules or `.py` files each worker imports first (planners of your own,
        `cidjax.planning.register_planner`): workers are fresh processes and know only
        what they import.
    """

    kind: str = "serial"
    workers: int = 0
    address: str | None = None
    plugins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise UserError(f"executor must be one of {', '.join(EXECUTORS)}, got {self.kind!r}")
        if isinstance(self.workers, bool) or int(self.workers) != self.workers or self.workers < 0:
            raise UserError(f"workers must be a non-negative integer, got {self.workers!r}")
        if self.address is not None and self.kind != "ray":
            raise UserError(f"an address is a setting of the ray executor, not of {self.kind!r}")


@dataclasses.dataclass(frozen=True)
class Task:
    """Episodes `episodes` of planner `planner` (at most one batch)."""

    planner: str
    episodes: tuple[int, ...]


@dataclasses.dataclass
class TaskResult:
    """What a worker returns for a task: its episode results, the traces its GIF chooser
    kept (candidates: the caller picks among all tasks'), and timing in seconds."""

    task: Task
    results: list[Any]
    traces: list[Any]
    compile_s: float
    run_s: float
    wall_s: float
    worker: int


@dataclasses.dataclass(frozen=True)
class WorkerContext:
    """Everything a worker needs besides its tasks (sent once per worker).

    Attributes:
      settings: the run's `EvalSettings`; world_config: its `WorldConfig`.
      classifiers: the classifiers as host (NumPy) arrays.
      plugins: modules or files to import before the first task.
    """

    settings: Any
    world_config: Any
    classifiers: Any
    plugins: tuple[str, ...] = ()


def make_tasks(planners: Sequence[str], pending: dict[str, list[int]], batch: int) -> list[Task]:
    """The tasks of a run: each planner's pending episodes in order, `batch` at a time."""
    return [
        Task(name, tuple(pending[name][start : start + batch]))
        for name in planners
        for start in range(0, len(pending[name]), batch)
    ]


def run_task(context: WorkerContext, task: Task, worker: int = 0) -> TaskResult:
    """Run one task in this process (what every worker does)."""
    from cidjax.evaluation.runner import gif_chooser, run_episodes

    start = time.perf_counter()
    chooser = gif_chooser() if context.settings.gifs else None
    results, traces, timing = run_episodes(
        task.planner,
        context.settings,
        task.episodes,
        context.world_config,
        context.classifiers,
        keep_trace=chooser,
    )
    return TaskResult(
        task=task,
        results=results,
        traces=traces,
        compile_s=timing["compile_s"],
        run_s=timing["run_s"],
        wall_s=time.perf_counter() - start,
        worker=worker,
    )


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _one_core_environment(core: int | None) -> None:
    """Set up a fresh worker process, before JAX starts its backend: XLA on one thread,
    the process pinned to `core` (when given), the compilation cache on."""
    flags = os.environ.get("XLA_FLAGS", "")
    if XLA_ONE_CORE_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {XLA_ONE_CORE_FLAG}".strip()
    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})
    from cidjax import compile_cache

    compile_cache.enable()


def _die_with_parent() -> None:
    """Linux: have the kernel kill this process when its parent dies (a killed
    `cidjax evaluate` leaves no workers behind)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def _import_plugins(plugins: Iterable[str]) -> None:
    if plugins:
        from cidjax.plugins import import_plugins

        import_plugins(list(plugins))


def _process_worker(connection: Any, context_bytes: bytes, worker: int, core: int | None):
    """A local worker: read tasks from `connection`, answer each with ("ok", TaskResult)
    or ("error", text); stop on None or when the parent is gone. The context arrives
    pickled and is read only after `_one_core_environment`: unpickling the classifiers
    starts JAX's backend, which reads XLA_FLAGS once."""
    _die_with_parent()
    _one_core_environment(core)
    try:
        context = pickle.loads(context_bytes)
        _import_plugins(context.plugins)
    except BaseException:
        connection.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            task = connection.recv()
        except EOFError:
            return
        if task is None:
            return
        try:
            connection.send(("ok", run_task(context, task, worker)))
        except BaseException:
            connection.send(("error", traceback.format_exc()))
            return


class _SerialPool:
    """One worker: this process."""

    def __init__(self, context: WorkerContext):
        self.context = context
        self.workers = 1
        self._done: collections.deque[TaskResult] = collections.deque()

    def submit(self, worker: int, task: Task) -> None:
        self._done.append(run_task(self.context, task, worker))

    def wait(self) -> TaskResult:
        return self._done.popleft()

    def close(self) -> None:
        pass


class _ProcessPool:
    """`workers` spawned processes, one per core, each fed tasks through a pipe."""

    def __init__(self, context: WorkerContext, workers: int):
        import multiprocessing

        spawn = multiprocessing.get_context("spawn")  # JAX does not survive a fork
        cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        context_bytes = pickle.dumps(context)
        self.workers = workers
        self._connections = []
        self._processes = []
        for worker in range(workers):
            core = cores[worker] if workers <= len(cores) else None
            parent_end, child_end = spawn.Pipe()
            process = spawn.Process(
                target=_process_worker,
                args=(child_end, context_bytes, worker, core),
                name=f"cidjax-worker-{worker}",
                daemon=True,
            )
            process.start()
            child_end.close()
            self._connections.append(parent_end)
            self._processes.append(process)
        self._busy: set[int] = set()

    def submit(self, worker: int, task: Task) -> None:
        self._busy.add(worker)
        try:
            self._connections[worker].send(task)
        except (BrokenPipeError, OSError):
            pass  # the worker has stopped; `wait` reads why

    def wait(self) -> TaskResult:
        from multiprocessing.connection import wait

        ready = wait([self._connections[w] for w in sorted(self._busy)])
        worker = self._connections.index(ready[0])
        self._busy.discard(worker)
        try:
            status, payload = self._connections[worker].recv()
        except EOFError:
            code = self._processes[worker].exitcode
            raise RuntimeError(
                f"evaluation worker {worker} died (exit code {code}); finished episodes are "
                "stored: rerun the same command to resume"
            ) from None
        if status == "error":
            raise RuntimeError(f"evaluation worker {worker} failed{WORKER_HINT}:\n{payload}")
        return payload

    def close(self) -> None:
        for connection in self._connections:
            try:
                connection.send(None)
            except (BrokenPipeError, OSError):
                pass
        for process in self._processes:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
                process.join()


class _RayPool:
    """`workers` Ray actors, each holding the context and its compiled programs."""

    def __init__(self, context: WorkerContext, workers: int, address: str | None):
        try:
            import ray
        except ImportError as error:
            raise UserError(
                f"--executor ray needs the ray extra: pip install 'cidjax[ray]' ({error})"
            ) from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            if address is None:
                ray.init(num_cpus=workers or available_cores(), include_dashboard=False)
            else:
                ray.init(address=address)
            self._started = True
        if not workers:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.workers = workers
        actor = ray.remote(num_cpus=1)(_RayWorker).options(
            runtime_env={"env_vars": {"XLA_FLAGS": XLA_ONE_CORE_FLAG}}
        )
        shared = ray.put(context)
        self._actors = [actor.remote(shared, worker) for worker in range(workers)]
        self._pending: dict[Any, int] = {}

    def submit(self, worker: int, task: Task) -> None:
        self._pending[self._actors[worker].run.remote(task)] = worker

    def wait(self) -> TaskResult:
        ready, _ = self._ray.wait(list(self._pending), num_returns=1)
        worker = self._pending.pop(ready[0])
        try:
            return self._ray.get(ready[0])
        except self._ray.exceptions.RayError as error:
            raise RuntimeError(
                f"evaluation worker {worker} (Ray actor) failed{WORKER_HINT}: {error}"
            ) from None

    def close(self) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        if self._started:
            self._ray.shutdown()


class _RayWorker:
    """The Ray actor of one worker."""

    def __init__(self, context: WorkerContext, worker: int):
        # XLA_FLAGS came with the actor's runtime_env: `context` was unpickled (and JAX's
        # backend started) before this runs; this turns the compilation cache on.
        _one_core_environment(None)
        _import_plugins(context.plugins)
        self.context = context
        self.worker = worker

    def run(self, task: Task) -> TaskResult:
        return run_task(self.context, task, self.worker)


def _open_pool(spec: ExecutorSpec, context: WorkerContext, num_tasks: int):
    if spec.kind == "serial":
        return _SerialPool(context)
    # Starting workers runs fork + exec (never a bare fork), which JAX warns about anyway.
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning
        )
        if spec.kind == "local":
            workers = min(spec.workers or available_cores(), max(num_tasks, 1))
            return _ProcessPool(context, workers)
        workers = min(spec.workers, num_tasks) if spec.workers else 0
        return _RayPool(context, workers, spec.address)


@dataclasses.dataclass
class _Program:
    """The scheduler's view of one compiled program's tasks."""

    tasks: collections.deque[Task]
    holders: set[int] = dataclasses.field(default_factory=set)
    compile_s: float | None = None
    task_s: float | None = None


def _choose_task(worker: int, programs: dict[Any, _Program]) -> tuple[Any, Task] | None:
    """The next task of an idle `worker`: one of a program it holds; else of a program
    nobody holds (the one with most tasks left); else of the program whose tasks left,
    shared among its holders, outlast a compile plus a task here (once a holder has
    timed both); else None (the worker waits)."""
    left = {key: p for key, p in programs.items() if p.tasks}
    own = [key for key, p in left.items() if worker in p.holders]
    if own:
        return own[0], left[own[0]].tasks.popleft()
    fresh = [key for key, p in left.items() if not p.holders]
    if fresh:
        key = max(fresh, key=lambda k: len(left[k].tasks))
        return key, left[key].tasks.popleft()
    worth = []
    for key, p in left.items():
        if p.compile_s is None or p.task_s is None:
            continue
        if len(p.tasks) * p.task_s / len(p.holders) > p.compile_s + p.task_s:
            worth.append((len(p.tasks) * p.task_s / len(p.holders), key))
    if worth:
        key = max(worth, key=lambda w: w[0])[1]
        return key, left[key].tasks.pop()
    return None


def run_tasks(
    spec: ExecutorSpec,
    context: WorkerContext,
    tasks: Sequence[Task],
    program_of: Callable[[str], Any],
    on_result: Callable[[TaskResult], None],
) -> None:
    """Run `tasks` on the executor of `spec`, calling `on_result` (in this process) as
    each finishes. `program_of(planner)` names the compiled program a planner runs
    (planners with equal names share compiles)."""
    if not tasks:
        return
    programs: dict[Any, _Program] = {}
    for task in tasks:
        key = program_of(task.planner)
        programs.setdefault(key, _Program(collections.deque())).tasks.append(task)
    pool = _open_pool(spec, context, len(tasks))
    try:
        idle = list(range(pool.workers))
        running: dict[int, Any] = {}
        while any(p.tasks for p in programs.values()) or running:
            for worker in list(idle):
                choice = _choose_task(worker, programs)
                if choice is None:
                    continue
                key, task = choice
                programs[key].holders.add(worker)
                running[worker] = key
                idle.remove(worker)
                pool.submit(worker, task)
            if not running:
                # every idle worker declined and none is busy: take any task left
                key = next(k for k, p in programs.items() if p.tasks)
                worker = idle.pop(0)
                programs[key].holders.add(worker)
                running[worker] = key
                pool.submit(worker, programs[key].tasks.popleft())
            result = pool.wait()
            key = running.pop(result.worker)
            idle.append(result.worker)
            program = programs[key]
            if result.compile_s > 0:
                program.compile_s = result.compile_s
            program.task_s = result.wall_s - result.compile_s
            on_result(result)
    finally:
        pool.close()
