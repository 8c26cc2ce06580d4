"""Where a sweep's batches run: this machine's cores, or a Dask cluster.

A sweep is cut into batches (`plan_batches`): scenarios that share simulation settings and path,
at most `batch_size` of them, stepped together in one MuJoCo model by `simulation.simulate`.
A batch is the unit of work, of persistence and of distribution: an executor runs batches and
hands each finished one back to the caller, in whatever order they finish. A scenario's result
does not depend on which batch it is in (the arms of a batch are independent kinematic trees),
so every executor gives the same numbers.

| executor        | how                                                             |
| --------------- | --------------------------------------------------------------- |
| `LocalExecutor` | a pool of worker processes (one per core by default; a worker that dies ends the sweep: `SweepWorkerDied`); workers=1 runs in this process |
| `DaskExecutor`  | each batch is one task of a Dask `distributed` cluster: a local one it starts, or an existing scheduler's address (the optional extra `cluster`) |
"""

from __future__ import annotations

import atexit
import contextlib
import gc
import math
import multiprocessing
import os
import queue as queue_module
import signal
import socket
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent import futures
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, Protocol

from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.kernel import loop
from afc_mujoco.mujoco_warnings import silence_mujoco_warnings
from afc_mujoco.process_exit import exit_at_once
from afc_mujoco.sim.scenario import Scenario
from afc_mujoco.sim.simulation import ScenarioResult, simulate
from afc_mujoco.user_parts import LoadedParts, load_parts, loaded_parts, part_failure

DEFAULT_BATCH_SIZE = 256  # arms per MuJoCo model: per-step Python costs are spread over many arms
MIN_SPLIT_ARMS = 4  # a batch is split to feed idle workers only while its parts keep this many arms
# A batch of n arms costs about (36 + 3.3 n) µs per step on a 2-core machine (16 and 8 arms, 100 s,
# RK4 at 1 ms, numpy engine): moving an arm-step to another core saves ARM_STEP_S; starting the pool of
# worker processes (spawn, imports) costs WORKER_START_S, so a lone batch is cut only when that saves more.
# The compiled engine steps an arm in about 2 µs (benchmarks/throughput.json) and its workers start numba
# too, so its break-even lies elsewhere (not measured); the plan does not follow the engine, so that a
# sweep's folder (plan.json, its batches) is the same on both.
ARM_STEP_S = 3.3e-6
WORKER_START_S = 1.0

ProgressCallback = Callable[[int], None]
ResultCallback = Callable[["Batch", list[ScenarioResult]], None]


@dataclass(frozen=True)
class Batch:
    """Scenarios run together in one model: their indices in the sweep and the scenarios."""

    batch_id: int
    indices: tuple[int, ...]
    scenarios: tuple[Scenario, ...]

    @property
    def arm_steps(self) -> int:
        """Simulated arm-steps of the batch (scenarios x steps)."""
        return sum(s.simulation.n_steps for s in self.scenarios)


def plan_batches(scenarios: Sequence[Scenario], *, batch_size: int = DEFAULT_BATCH_SIZE,
                 workers: int = 1) -> list[Batch]:
    """Cut scenarios into batches, deterministically.

    Scenarios with equal simulation settings and path form a group (groups in order of first
    appearance, members in index order); each group is cut into equal contiguous parts of at
    most batch_size. While there are fewer batches than workers, the group with the largest
    parts is cut once more, as long as its parts keep MIN_SPLIT_ARMS arms, and, when the sweep
    would otherwise be one batch run in this process, as long as the cut saves more time than
    the workers take to start (ARM_STEP_S per arm-step taken off the longest batch against
    WORKER_START_S): a 16-scenario sweep of 100 s runs on two cores, one of 10 s on one.
    """
    if batch_size < 1:
        raise ValueError("batch_size must be at least 1")
    groups: dict[Any, list[int]] = {}
    for index, scenario in enumerate(scenarios):
        groups.setdefault((scenario.simulation, scenario.path), []).append(index)
    members = list(groups.values())
    parts = [math.ceil(len(m) / batch_size) for m in members]

    def part_cost(g: int) -> float:
        return len(members[g]) / parts[g] * scenarios[members[g][0]].simulation.n_steps

    def saving_s(g: int) -> float:
        """Time a further cut of group g takes off its longest part [s]."""
        arms = len(members[g])
        moved = math.ceil(arms / parts[g]) - math.ceil(arms / (parts[g] + 1))
        return moved * scenarios[members[g][0]].simulation.n_steps * ARM_STEP_S

    while sum(parts) < workers:
        splittable = [g for g in range(len(members)) if len(members[g]) / (parts[g] + 1) >= MIN_SPLIT_ARMS]
        if not splittable:
            break
        chosen = max(splittable, key=part_cost)
        if sum(parts) == 1 and saving_s(chosen) < WORKER_START_S:
            break  # one batch in this process is done before a pool would have started
        parts[chosen] += 1
    batches: list[Batch] = []
    for group, count in zip(members, parts, strict=True):
        size, extra = divmod(len(group), count)
        start = 0
        for part in range(count):
            stop = start + size + (1 if part < extra else 0)
            indices = tuple(group[start:stop])
            batches.append(Batch(len(batches), indices, tuple(scenarios[i] for i in indices)))
            start = stop
    return batches


def run_batch(batch: Batch, progress: ProgressCallback | None = None) -> list[ScenarioResult]:
    """Simulate one batch (no traces); results in the batch's order."""
    return simulate(list(batch.scenarios), progress=progress)


@dataclass(frozen=True)
class _Ran:
    """A batch's results as a worker hands them back, with what compiling the loop cost that worker for it."""

    results: list[ScenarioResult]
    compile_s: float  # [s] spent compiling loops not in the cache yet (0 when every one was)
    process: str  # which process ran it: the host and its pid


def _timed_batch(batch: Batch, progress: ProgressCallback | None = None) -> _Ran:
    """run_batch, with the time this process spent compiling loops for it."""
    before = loop.compile_time_s()
    results = run_batch(batch, progress)
    return _Ran(results, loop.compile_time_s() - before, f"{socket.gethostname()}:{os.getpid()}")


def _run_elsewhere(batch: Batch, progress: ProgressCallback | None = None) -> _Ran:
    """run_batch in a worker process; a user's part that fails is an AfcMujocoError saying where (its traceback's
    frames stay in the worker: the caller would get them as text)."""
    try:
        return _timed_batch(batch, progress)
    except Exception as error:
        failure = part_failure(error)
        if failure is None:
            raise
        raise AfcMujocoError(failure) from None


def _quiet_batch(batch: Batch) -> _Ran:
    """run_batch on a Dask worker, with MuJoCo's warnings about diverging arms silenced there too."""
    silence_mujoco_warnings()
    return _run_elsewhere(batch)


def largest_first(batches: Sequence[Batch]) -> list[Batch]:
    """Batches by decreasing arm-steps (ties by id): the longest start first, so workers end together."""
    return sorted(batches, key=lambda b: (-b.arm_steps, b.batch_id))


class Executor(Protocol):
    """Runs batches; calls on_result(batch, results) in the calling thread as each one finishes.

    compile_s (optional for an executor of one's own): after run, the longest time any one of its processes spent
    compiling the simulation loop (machine code not in the cache yet) [s]; processes compile at the same time, so
    this is about what compiling added to the run's wall time."""

    name: str
    workers: int

    def run(self, batches: Sequence[Batch], on_result: ResultCallback,
            progress: ProgressCallback | None = None) -> None: ...


# --- this machine ------------------------------------------------------------------------------

_progress_queue: Any = None
_load_error: str | None = None
_STEPS, _COMPILING = "steps", "compiling"  # what a worker's message on the progress queue is about


def _tell_parent(note: str) -> None:
    """A worker's `loop.tell_compiling`: the note goes to the parent, which shows it once."""
    if _progress_queue is not None:
        _progress_queue.put((_COMPILING, note))


def _worker_start(progress_queue: Any, parts: LoadedParts = ((), ())) -> None:
    """Pool worker set-up: Ctrl-C is the parent's to handle; progress goes back through a queue; the
    user's parts are loaded first, so that batches naming them can be unpickled; MuJoCo's warnings
    about diverging arms are silenced, as in the command's own process; the worker will exit without the
    interpreter's teardown (`exit_at_once`), which the sweep would wait for when the pool shuts down (0.4 s)."""
    global _progress_queue, _load_error
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Registered now, it runs after the exit handlers registered later (numba's) and skips those registered
    # before (multiprocessing's own, whose work `Process._bootstrap` has done: results sent, queues flushed).
    atexit.register(exit_at_once, 0)
    silence_mujoco_warnings()
    loop.tell_compiling = _tell_parent  # said by the parent (a worker's own line would break its progress bar)
    _progress_queue = progress_queue
    try:
        load_parts(parts)
    except AfcMujocoError as error:  # reported by the first batch: a failing initializer would hang the pool
        _load_error = str(error)


def _worker_run(batch: Batch) -> _Ran:
    if _load_error is not None:
        raise AfcMujocoError(f"a sweep worker cannot load a part: {_load_error}")
    queue = _progress_queue
    return _run_elsewhere(batch, progress=None if queue is None
                          else lambda steps: queue.put((_STEPS, (batch.batch_id, steps))))


class _CompileTimes:
    """The time each process spent compiling during a run, from the batches it handed back."""

    def __init__(self) -> None:
        self.by_process: dict[str, float] = {}

    def add(self, ran: _Ran) -> list[ScenarioResult]:
        self.by_process[ran.process] = self.by_process.get(ran.process, 0.0) + ran.compile_s
        return ran.results

    @property
    def longest_s(self) -> float:
        return max(self.by_process.values(), default=0.0)


class LocalExecutor:
    """Batches on this machine: a pool of `workers` processes (spawned), or this process if 1."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError("workers must be at least 1")
        self.compile_s = 0.0

    def run(self, batches: Sequence[Batch], on_result: ResultCallback,
            progress: ProgressCallback | None = None) -> None:
        ordered = largest_first(batches)
        compiling = _CompileTimes()
        try:
            if self.workers == 1 or len(ordered) <= 1:
                for batch in ordered:
                    on_result(batch, compiling.add(_timed_batch(batch, progress)))
            else:
                self._run_on_pool(ordered, on_result, progress, compiling)
        finally:
            self.compile_s = compiling.longest_s

    def _run_on_pool(self, ordered: list[Batch], on_result: ResultCallback, progress: ProgressCallback | None,
                     compiling: _CompileTimes) -> None:
        context = multiprocessing.get_context("spawn")  # no fork of a process with threads
        progress_queue = context.Queue()
        # concurrent.futures' pool, not multiprocessing.Pool: a worker that dies (a script without the
        # `__main__` guard, which every spawned worker re-runs; a crash in C) breaks it, where Pool would
        # start a new worker for ever
        pool = ProcessPoolExecutor(min(self.workers, len(ordered)), mp_context=context,
                                   initializer=_worker_start, initargs=(progress_queue, loaded_parts()))
        steps = _BatchSteps(progress)
        try:
            pending = {pool.submit(_worker_run, batch): batch for batch in ordered}
            while pending:
                done, _ = futures.wait(pending, timeout=0.1, return_when=futures.FIRST_COMPLETED)
                _drain(progress_queue, steps)
                for future in sorted(done, key=lambda f: (f.exception() is not None, pending[f].batch_id)):
                    batch = pending.pop(future)
                    results = compiling.add(future.result())
                    steps.finished(batch)
                    on_result(batch, results)
            _drain(progress_queue, steps)  # late ones, so that no worker waits to send them
        except BrokenProcessPool:
            _stop_workers(pool)
            raise SweepWorkerDied(
                "a sweep worker process ended before handing back its batch (killed, crashed, or a script that "
                "runs a sweep outside `if __name__ == \"__main__\":`, which every spawned worker re-runs); the "
                "finished batches are kept: resume the sweep to run the rest") from None
        except BaseException:
            _stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)  # joins the workers (ended above if they were running)
            progress_queue.close()


class SweepWorkerDied(AfcMujocoError, RuntimeError):
    """A worker process of the local pool ended (exit, signal, crash) before handing back its batch."""


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's workers now, their running batches with them (Ctrl-C, a failure)."""
    for process in list((pool._processes or {}).values()):  # no public way before Python 3.14's terminate_workers
        process.terminate()


class _BatchSteps:
    """Progress per batch, as the workers report it, passed on: a batch's steps not yet reported when its
    results arrive (they come through another queue, and may be ahead) are passed on then, and those that
    arrive after are dropped, so that the arm-steps done agree with the batches done. A worker's note that it
    compiles is told (`loop.tell_compiling`) once."""

    def __init__(self, progress: ProgressCallback | None) -> None:
        self.progress = progress
        self.passed_on: dict[int, int] = {}
        self.done: set[int] = set()
        self.told: set[str] = set()

    def compiling(self, note: str) -> None:
        if note not in self.told:
            self.told.add(note)
            loop.tell_compiling(note)

    def reported(self, message: tuple[int, int]) -> None:
        batch_id, steps = message
        if batch_id not in self.done:
            self._pass_on(batch_id, steps)

    def finished(self, batch: Batch) -> None:
        self.done.add(batch.batch_id)
        self._pass_on(batch.batch_id, batch.arm_steps - self.passed_on.get(batch.batch_id, 0))

    def _pass_on(self, batch_id: int, steps: int) -> None:
        self.passed_on[batch_id] = self.passed_on.get(batch_id, 0) + steps
        if self.progress is not None and steps > 0:
            self.progress(steps)


def _drain(progress_queue: Any, steps: _BatchSteps) -> None:
    """Hand the messages the workers have queued so far to steps (no waiting)."""
    try:
        while True:
            kind, message = progress_queue.get_nowait()
            if kind == _COMPILING:
                steps.compiling(message)
            else:
                steps.reported(message)
    except queue_module.Empty:
        pass


# --- a Dask cluster -----------------------------------------------------------------------------


class ClusterError(AfcMujocoError, RuntimeError):
    """The cluster extra is not installed, or its scheduler cannot be reached."""


class DaskExecutor:
    """Each batch is one task of a Dask distributed cluster.

    address: a running scheduler (e.g. tcp://head:8786, whose workers have afc-mujoco installed),
    contacted once here (within connect_timeout_s) so that a wrong address fails before the
    sweep starts; workers then defaults to the cluster's total threads, which sets how finely
    the sweep is cut. None starts a LocalCluster of `workers` single-threaded worker processes
    on this machine, listening on the loopback address only, and closes it at the end.
    Progress advances per finished batch.
    """

    name = "dask"

    def __init__(self, address: str | None = None, workers: int | None = None, *,
                 connect_timeout_s: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise ClusterError("the dask executor needs the extra 'cluster': pip install 'afc-mujoco[cluster]'") from None
        self.address = address
        if address is not None:
            failure = None
            try:
                with Client(address, timeout=connect_timeout_s) as client:
                    threads = sum(client.nthreads().values())
            except Exception as error:  # a bad address is a ValueError, TypeError, ...; no answer an OSError
                failure = f"cannot reach the Dask scheduler '{address}': {error}"
            if failure is not None:
                # The half-made Client closes its event loop when collected: collect it now, not at a moment
                # when the garbage collector interrupts a later Client's start (whose lock its close then
                # waits for: a deadlock in distributed 2026.11, seen in the test suite).
                gc.collect()
                raise ClusterError(failure)
            workers = workers if workers is not None else max(threads, 1)
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError("workers must be at least 1")
        self.compile_s = 0.0

    def run(self, batches: Sequence[Batch], on_result: ResultCallback,
            progress: ProgressCallback | None = None) -> None:
        import logging

        from distributed import Client, LocalCluster, as_completed

        self.compile_s = 0.0
        if not batches:
            return
        cluster = None
        try:
            if self.address is None:
                with _workers_ignore_ctrl_c():
                    cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", dashboard_address=None,
                                           silence_logs=logging.ERROR)
                client = Client(cluster)
            else:
                client = Client(self.address, timeout=30)
        except OSError as error:
            if cluster is not None:
                cluster.close()
            raise ClusterError(f"cannot reach the Dask scheduler '{self.address}': {error}") from None
        futures: dict[Any, Batch] = {}
        compiling = _CompileTimes()
        try:
            run = uuid.uuid4().hex[:12]  # task keys unique on a scheduler shared with other sweeps
            futures = {client.submit(_quiet_batch, batch, key=f"afc-mujoco-{run}-batch-{batch.batch_id}",
                                     pure=False): batch for batch in largest_first(batches)}
            for future in as_completed(list(futures)):
                batch = futures[future]
                results = compiling.add(future.result())
                if progress is not None:
                    progress(batch.arm_steps)
                on_result(batch, results)
        except BaseException:
            client.cancel(list(futures))
            raise
        finally:
            self.compile_s = compiling.longest_s
            client.close()
            if cluster is not None:
                cluster.close()


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """SIGINT ignored while the local cluster starts its worker processes, which inherit that (Python keeps an
    ignored SIGINT ignored): Ctrl-C, sent to the whole process group, is this process's to handle (it closes
    the cluster), not theirs to print tracebacks of. Only from the main thread (the one signals go to)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
