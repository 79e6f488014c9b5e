"""Parallel trial execution with a progress bar.

Jobs are plain picklable dataclasses; each worker process builds its own controller and plant,
so trials are independent and reproducible from (scenario, method, seed).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable, TypeVar

J = TypeVar("J")
R = TypeVar("R")


def default_workers() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _progress():
    """A live bar on a terminal; elsewhere (logs, CI) rich prints nothing live, so run_parallel
    also prints one line per finished job. (rich is imported here: a robot install has none.)"""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("eta"),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
    )


def _init_worker() -> None:
    # one BLAS/OpenMP thread per worker: trials are the unit of parallelism
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def run_parallel(
    fn: Callable[[J], R],
    jobs: Iterable[J],
    workers: int,
    description: str,
    describe: Callable[[J, R], str] | None = None,
) -> list[R]:
    """Run fn over jobs in ``workers`` processes (in-process when workers == 1); results in job order."""
    jobs = list(jobs)
    results: list[R | None] = [None] * len(jobs)
    with _progress() as progress:
        task = progress.add_task(description, total=len(jobs), last="")
        done = [0]

        def finished(i: int) -> None:
            done[0] += 1
            text = describe(jobs[i], results[i]) if describe else ""
            progress.update(task, advance=1, last=text)
            if not progress.console.is_terminal:
                print(f"[{done[0]}/{len(jobs)}] {text}", flush=True)

        if workers <= 1 or len(jobs) <= 1:
            for i, job in enumerate(jobs):
                results[i] = fn(job)
                finished(i)
        else:
            ctx = mp.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx, initializer=_init_worker) as pool:
                futures = {pool.submit(fn, job): i for i, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    finished(i)
    return results  # type: ignore[return-value]
