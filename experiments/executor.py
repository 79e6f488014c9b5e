"""Where trials run: one interface over a local process pool, the calling process, or a Dask cluster.

    with open_executor(workers=4) as ex:               # or scheduler="tcp://HOST:8786"
        task = ex.submit(run_job, job)                  # -> task id (int)
        for done in ex.poll(timeout_s=0.2):             # finished tasks since the last poll
            done.task, done.value, done.error           # error: the worker's traceback text

A job is a picklable value and ``fn`` a module-level function (a Dask worker imports it by name,
so the workers need the project installed, or its tree on PYTHONPATH). Trials are deterministic
given their job, so where a job runs does not change its row.

- ``LocalExecutor``: ``workers`` spawned processes, one job each at a time. A worker that dies
  (killed, out of memory) loses only the job it was running, which goes back to the queue (after
  ``MAX_JOB_DEATHS`` deaths on the same job it is reported as an error); a new worker replaces it.
  ``shutdown(cancel=True)`` kills the workers at once, so a long trial never delays a stop.
- ``InlineExecutor``: jobs run in the calling process inside ``poll`` (for debugging and tests;
  the commands use a process even for one worker, since a trial blocked in C code cannot be
  interrupted in-process).
- ``DaskExecutor``: a ``distributed.Client`` on an existing scheduler. The scheduler reschedules
  the tasks of a worker it loses (Dask's ``allowed-failures``, default 3). ``shutdown(cancel=True)``
  cancels every task of this run; a task already running on a worker thread finishes there in
  the background and its result is dropped (a thread cannot be killed).

``poll`` waits at most ``timeout_s``, so the caller sees a stop signal within that time.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import signal
import time
import traceback
import uuid
from collections import deque
from dataclasses import dataclass
from multiprocessing.connection import wait as wait_connections
from typing import Any, Callable

MAX_JOB_DEATHS = 3  # a job whose worker dies this often is reported as failed (it likely kills workers)
DASK_CONNECT_TIMEOUT_S = 10.0
SHUTDOWN_JOIN_S = 1.0
ONE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


class ExecutorError(RuntimeError):
    """The executor cannot be set up (e.g. no scheduler at the address); the message is one line."""


@dataclass(frozen=True)
class Done:
    """A finished task: ``value`` (the function's return) or ``error`` (traceback text)."""

    task: int
    value: Any = None
    error: str | None = None


class Executor:
    """Base: ``submit`` / ``poll`` / ``shutdown`` (see the module docstring)."""

    kind = "base"

    def __init__(self) -> None:
        self._next_task = 0

    def _new_task(self) -> int:
        self._next_task += 1
        return self._next_task

    def capacity(self) -> int:
        """Jobs that can run at once (Dask: the cluster's threads now)."""
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def submit(self, fn: Callable[[Any], Any], job: Any) -> int:
        raise NotImplementedError

    def poll(self, timeout_s: float) -> list[Done]:
        raise NotImplementedError

    def shutdown(self, cancel: bool = False) -> None:
        raise NotImplementedError

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.shutdown(cancel=exc_type is not None)


# ---------------------------------------------------------------------------------------------
# in the calling process
# ---------------------------------------------------------------------------------------------


class InlineExecutor(Executor):
    kind = "inline"

    def __init__(self) -> None:
        super().__init__()
        self._queue: deque[tuple[int, Callable, Any]] = deque()

    def capacity(self) -> int:
        return 1

    def describe(self) -> str:
        return "this process"

    def submit(self, fn, job) -> int:
        task = self._new_task()
        self._queue.append((task, fn, job))
        return task

    def poll(self, timeout_s: float) -> list[Done]:
        if not self._queue:
            time.sleep(timeout_s)
            return []
        task, fn, job = self._queue.popleft()
        try:
            return [Done(task, fn(job))]
        except Exception:  # noqa: BLE001 - reported to the caller with its traceback
            return [Done(task, error=traceback.format_exc())]

    def shutdown(self, cancel: bool = False) -> None:
        self._queue.clear()


# ---------------------------------------------------------------------------------------------
# local process pool
# ---------------------------------------------------------------------------------------------


def _worker_main(conn) -> None:
    """A pool worker: run (task, fn, job) messages until the pipe closes or None arrives."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole process group: the parent stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for var in ONE_THREAD_ENV:  # trials are the unit of parallelism (set before numpy is imported)
        os.environ[var] = "1"
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task, fn, job = msg
        try:
            reply = (task, True, fn(job))
        except Exception:  # noqa: BLE001 - reported to the parent
            reply = (task, False, traceback.format_exc())
        try:
            conn.send(reply)
        except (BrokenPipeError, EOFError, OSError):
            return
        except Exception:  # noqa: BLE001 - the result did not pickle
            conn.send((task, False, traceback.format_exc()))


@dataclass
class _Worker:
    process: Any
    conn: Any
    task: int | None = None


class LocalExecutor(Executor):
    kind = "local"

    def __init__(self, workers: int) -> None:
        super().__init__()
        if workers < 1:
            raise ValueError("workers must be >= 1")
        self.workers = int(workers)
        self._ctx = mp.get_context("spawn")
        self._pool: list[_Worker] = []
        self._queue: deque[int] = deque()
        self._jobs: dict[int, tuple[Callable, Any]] = {}
        self._deaths: dict[int, int] = {}
        self._failed: list[Done] = []
        self.worker_deaths = 0  # workers lost so far (their jobs were resubmitted)

    def capacity(self) -> int:
        return self.workers

    def describe(self) -> str:
        return f"{self.workers} local worker process{'es' if self.workers != 1 else ''}"

    def submit(self, fn, job) -> int:
        task = self._new_task()
        self._jobs[task] = (fn, job)
        self._queue.append(task)
        self._dispatch()
        return task

    def worker_pids(self) -> list[int]:
        return [w.process.pid for w in self._pool if w.process.pid is not None]

    def _start_worker(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_worker_main, args=(child,), daemon=True, name="copa-trial-worker")
        proc.start()
        child.close()
        w = _Worker(proc, parent)
        self._pool.append(w)
        return w

    def _dispatch(self) -> None:
        while self._queue:
            idle = next((w for w in self._pool if w.task is None and w.process.is_alive()), None)
            if idle is None:
                if len(self._pool) >= self.workers:
                    return
                idle = self._start_worker()
            task = self._queue.popleft()
            fn, job = self._jobs[task]
            try:
                idle.conn.send((task, fn, job))
            except (BrokenPipeError, EOFError, OSError):
                self._queue.appendleft(task)
                self._lost(idle, requeue=False)
                continue
            idle.task = task

    def _lost(self, w: _Worker, requeue: bool = True) -> None:
        """Worker ``w`` died: drop it; its job goes back to the front of the queue."""
        if w not in self._pool:
            return
        self._pool.remove(w)
        self.worker_deaths += 1
        if w.process.is_alive():
            w.process.kill()
        w.process.join(SHUTDOWN_JOIN_S)
        w.conn.close()
        task, w.task = w.task, None
        if task is None or not requeue:
            return
        self._deaths[task] = self._deaths.get(task, 0) + 1
        if self._deaths[task] >= MAX_JOB_DEATHS:
            self._jobs.pop(task, None)
            self._failed.append(Done(task, error=f"its worker process died {MAX_JOB_DEATHS} times "
                                                 f"(last exit code {w.process.exitcode})"))
        else:
            self._queue.appendleft(task)

    def poll(self, timeout_s: float) -> list[Done]:
        self._dispatch()
        out, self._failed = self._failed, []
        busy = [w for w in self._pool if w.task is not None]
        if not busy:
            if not out:
                time.sleep(timeout_s)
            return out
        by_obj: dict[Any, _Worker] = {}
        for w in busy:
            by_obj[w.conn] = w
            by_obj[w.process.sentinel] = w
        ready = wait_connections(list(by_obj), timeout_s)
        dead = []
        for obj in ready:
            w = by_obj[obj]
            if obj is w.process.sentinel:
                dead.append(w)
                continue
            try:
                task, ok, payload = w.conn.recv()
            except (EOFError, OSError):
                dead.append(w)
                continue
            w.task = None
            self._jobs.pop(task, None)
            out.append(Done(task, payload) if ok else Done(task, error=payload))
        for w in dead:
            self._lost(w)
        out.extend(self._failed)
        self._failed = []
        self._dispatch()
        return out

    def shutdown(self, cancel: bool = False) -> None:
        """cancel: kill the workers now (running jobs are lost); else let idle workers exit."""
        for w in self._pool:
            if cancel or w.task is not None:
                if w.process.is_alive():
                    w.process.kill()
            else:
                try:
                    w.conn.send(None)
                except (BrokenPipeError, OSError):
                    pass
        deadline = time.monotonic() + SHUTDOWN_JOIN_S
        for w in self._pool:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join(SHUTDOWN_JOIN_S)
            w.conn.close()
        self._pool.clear()
        self._queue.clear()
        self._jobs.clear()


# ---------------------------------------------------------------------------------------------
# Dask cluster
# ---------------------------------------------------------------------------------------------


class DaskExecutor(Executor):
    kind = "dask"

    def __init__(self, address: str, connect_timeout_s: float = DASK_CONNECT_TIMEOUT_S) -> None:
        super().__init__()
        from distributed import Client

        self.address = address
        try:
            self.client = Client(address, timeout=connect_timeout_s, set_as_default=False)
        except Exception as err:  # noqa: BLE001 - OSError, TimeoutError, comm errors: one line for the user
            raise ExecutorError(f"cannot connect to the Dask scheduler at {address} "
                                f"within {connect_timeout_s:g} s: {' '.join(str(err).split())}") from None
        self._prefix = f"copa-{uuid.uuid4().hex[:10]}"
        self._done: queue.SimpleQueue[int] = queue.SimpleQueue()
        self._futures: dict[int, Any] = {}
        self._jobs: dict[int, tuple[Callable, Any]] = {}
        self._resubmits: dict[int, int] = {}

    def capacity(self) -> int:
        try:
            return max(1, sum(self.client.nthreads().values()))
        except Exception:  # noqa: BLE001 - scheduler briefly unreachable: assume one slot
            return 1

    def describe(self) -> str:
        try:
            n = len(self.client.nthreads())
        except Exception:  # noqa: BLE001
            n = "?"
        return f"Dask cluster {self.address} ({n} workers, {self.capacity()} threads)"

    def _submit_future(self, task: int) -> None:
        fn, job = self._jobs[task]
        attempt = self._resubmits.get(task, 0)
        fut = self.client.submit(fn, job, key=f"{self._prefix}-{task}-{attempt}", pure=False)
        fut.add_done_callback(lambda _f, task=task: self._done.put(task))  # runs in a client thread
        self._futures[task] = fut

    def submit(self, fn, job) -> int:
        task = self._new_task()
        self._jobs[task] = (fn, job)
        self._submit_future(task)
        return task

    def poll(self, timeout_s: float) -> list[Done]:
        try:
            tasks = [self._done.get(timeout=timeout_s)]
        except queue.Empty:
            return []
        while True:
            try:
                tasks.append(self._done.get_nowait())
            except queue.Empty:
                break
        out = []
        for task in tasks:
            fut = self._futures.get(task)
            if fut is None or not fut.done():
                continue
            if fut.status == "finished":
                value = fut.result()
                out.append(Done(task, value))
            elif fut.status == "cancelled" and self._resubmits.get(task, 0) < MAX_JOB_DEATHS:
                # cancelled by the cluster (e.g. a scheduler restart), not by us: run it again
                self._resubmits[task] = self._resubmits.get(task, 0) + 1
                self._submit_future(task)
                continue
            else:
                exc = fut.exception()
                tb = "".join(traceback.format_exception(type(exc), exc, fut.traceback())) if exc else f"task {fut.status}"
                out.append(Done(task, error=tb))
            self._futures.pop(task, None)
            self._jobs.pop(task, None)
        return out

    def shutdown(self, cancel: bool = False) -> None:
        futures = list(self._futures.values())
        self._futures.clear()
        self._jobs.clear()
        try:
            if futures:
                self.client.cancel(futures, force=True)
        finally:
            self.client.close(timeout=2)


def default_workers() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def open_executor(workers: int | None = None, scheduler: str | None = None, jobs: int | None = None) -> Executor:
    """The executor of a command's ``--workers`` / ``--scheduler``: Dask when a scheduler address
    is given; else a local pool of ``workers`` processes (at most ``jobs`` of them). One worker is
    a process too: a trial blocked in C (a solver set-up, a compiler run) cannot delay a stop."""
    if scheduler:
        return DaskExecutor(scheduler)
    n = int(workers) if workers else default_workers()
    if jobs is not None:
        n = max(1, min(n, int(jobs)))
    return LocalExecutor(n)
