"""The one way the experiment commands run their trials.

``TrialRun`` ties the pieces together for a command with ``--out``:

    with TrialRun(args, "compare", options, outputs=("summary.json", ...)) as run:
        rows = run.run(run_job, jobs, keys, "compare (3 trials x 2 methods)", describe)

- ``--out`` with results is refused unless ``--force`` (start over: the stored trials and the
  command's outputs are removed) or ``--resume`` (stored trials whose job is unchanged are kept);
- the remaining jobs go to the executor (``--workers`` local processes, or ``--scheduler``'s
  Dask cluster), each row is stored as it arrives (``experiments.store``), with a progress bar
  (a line per trial when stdout is not a terminal);
- the rows come back in job order, read from the store, so a resumed and an uninterrupted run
  summarize the same data.

``experiment_command`` wraps a command's ``func(args)``: SIGINT/SIGTERM stop it (workers killed or
cancelled, within ~0.2 s plus the shutdown) and it prints how to resume; ``--out`` misuse, an
unreachable scheduler, a trial that raised: one line, exit 2 (1 for a trial's exception).
"""

from __future__ import annotations

import functools
import shlex
import sys
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from common.config import ConfigError
from experiments.cliopts import UsageError
from experiments.executor import ExecutorError, default_workers, open_executor
from experiments.interrupt import Interrupted, stop_on_signals
from experiments.store import (OutError, ResultStore, has_results, job_fingerprint, option_changes, read_run_file,
                               stored_count, write_run_file)

POLL_S = 0.2  # longest wait between checks for a stop signal
ERROR_FILE = "error.txt"


def workers_of(args) -> int | None:
    """The local worker count a command runs with (None on a Dask cluster)."""
    if getattr(args, "scheduler", None):
        return None
    return getattr(args, "workers", None) or default_workers()


class TrialFailed(RuntimeError):
    """A job raised (a bug, not a trial outcome): ``key`` and the worker's traceback."""

    def __init__(self, key: str, traceback_text: str) -> None:
        last = (traceback_text.strip().splitlines() or ["?"])[-1]
        super().__init__(f"trial {key} raised {last}")
        self.key = key
        self.traceback_text = traceback_text


def progress_bar():
    """A live bar on a terminal; elsewhere (logs, CI) rich prints nothing live, so the callers
    also print one line per finished job. (rich is imported here: a robot install has none.)"""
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


def default_files(job) -> tuple:
    """The config files a trial job names (their contents go into its fingerprint)."""
    return (getattr(job, "vehicle_path", None), getattr(job, "sim_path", None), getattr(job, "model_path", None))


def resume_command(argv: Sequence[str]) -> str:
    """The command line that resumes ``copa <argv>``."""
    args = [a for a in argv if a not in ("--force", "--resume")]
    return "copa " + shlex.join([*args, "--resume"])


class TrialRun:
    """One command's trials in ``args.out`` (see the module docstring). ``options``: what decides
    the results (stored in run.json for ``--resume``'s message); ``outputs``: the files the command
    writes when done (``--force`` removes them with the stored trials)."""

    def __init__(self, args, command: str, options: dict, outputs: Iterable[str] = ()) -> None:
        self.args = args
        self.command = command
        self.out = Path(args.out)
        self.options = dict(options)
        self.outputs = tuple(outputs)
        self.store = ResultStore(self.out)
        self.kept = 0  # finished trials in the store that this run's jobs use
        self.total = 0

    def __enter__(self) -> "TrialRun":
        force, resume = bool(getattr(self.args, "force", False)), bool(getattr(self.args, "resume", False))
        if has_results(self.out, self.outputs) and not (force or resume):
            n = stored_count(self.out)
            raise OutError(f"--out {self.out} already holds results{f' ({n} trials)' if n else ''}: "
                           "pass --resume to continue that run or --force to start over")
        self.previous = read_run_file(self.out)
        self.store.open()
        try:
            if force:
                self.store.clear()
                for name in self.outputs:
                    (self.out / name).unlink(missing_ok=True)
        except BaseException:
            self.store.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.store.close()

    def run(self, fn: Callable[[Any], dict], jobs: Sequence[Any], keys: Sequence[str], description: str,
            describe: Callable[[Any, dict], str] | None = None,
            files: Callable[[Any], Iterable] = default_files) -> list[dict]:
        """Run the jobs not yet in the store; every row (stored ones too) in job order."""
        if len(set(keys)) != len(keys):
            raise ValueError("job keys must be unique")
        prints = [job_fingerprint(fn, j, files(j)) for j in jobs]
        todo = [i for i, k in enumerate(keys) if not self.store.finished(k, prints[i])]
        self.total, self.kept = len(jobs), len(jobs) - len(todo)
        if getattr(self.args, "resume", False) and len(self.store) and not self.kept:
            old = (self.previous or {}).get("options", {})
            changed = option_changes(old, self.options)
            why = "; ".join(changed) if changed else "a config file it names changed"
            raise OutError(f"--resume: none of the {len(self.store)} trials in {self.out} belongs to this run ({why}); "
                           "use the same options, or --force to start over")
        write_run_file(self.out, getattr(self.args, "argv", sys.argv[1:]), self.options)
        if self.kept:
            print(f"{self.command}: {self.kept} of {self.total} trials already in {self.out}", flush=True)
        index = {k: i for i, k in enumerate(keys)}
        try:
            if todo:
                run_on_executor(self.args, fn, [(keys[i], jobs[i]) for i in todo], description, describe,
                                total=self.total, done=self.kept,
                                on_row=lambda key, job, row: self._stored(key, row, prints[index[key]]))
        except Interrupted as stop:
            # count what the store holds: a stop may land between a row's write and the counter
            stop.kept = sum(1 for k, p in zip(keys, prints) if self.store.finished(k, p))
            stop.total = self.total
            raise
        return [self.store.row(k) for k in keys]

    def _stored(self, key, row, fingerprint) -> None:
        self.store.add(key, fingerprint, row)
        self.kept += 1


def run_on_executor(args, fn: Callable, keyed_jobs: Sequence[tuple[str, Any]], description: str,
                    describe: Callable[[Any, dict], str] | None, total: int | None = None, done: int = 0,
                    on_row: Callable[[str, Any, dict], None] | None = None) -> dict[str, dict]:
    """Run (key, job) pairs on ``args``' executor with a progress bar; ``on_row(key, job, row)`` as
    each finishes. Returns {key: row}. A job that raised ends the run with TrialFailed."""
    total = len(keyed_jobs) + done if total is None else total
    rows: dict[str, dict] = {}
    with open_executor(getattr(args, "workers", None), getattr(args, "scheduler", None), len(keyed_jobs)) as ex:
        if ex.kind == "dask":
            print(f"{description}: on {ex.describe()}", flush=True)
        with progress_bar() as progress:
            bar = progress.add_task(description, total=total, completed=done, last="")
            count = [done]
            pending = {ex.submit(fn, job): (key, job) for key, job in keyed_jobs}
            while pending:
                for d in ex.poll(POLL_S):
                    key, job = pending.pop(d.task)
                    if d.error is not None:
                        raise TrialFailed(key, d.error)
                    rows[key] = d.value
                    if on_row is not None:
                        on_row(key, job, d.value)
                    count[0] += 1
                    text = describe(job, d.value) if describe else key
                    progress.update(bar, advance=1, last=text)
                    if not progress.console.is_terminal:
                        print(f"[{count[0]}/{total}] {text}", flush=True)
    return rows


def run_parallel(fn: Callable, jobs: Iterable, workers: int, description: str,
                 describe: Callable[[Any, dict], str] | None = None, scheduler: str | None = None) -> list:
    """Results of fn over jobs in job order, nothing stored (for ad hoc use; commands use TrialRun)."""
    jobs = list(jobs)

    class _A:
        pass

    a = _A()
    a.workers, a.scheduler = workers, scheduler
    rows = run_on_executor(a, fn, [(str(i), j) for i, j in enumerate(jobs)], description, describe)
    return [rows[str(i)] for i in range(len(jobs))]


def experiment_command(name: str) -> Callable:
    """Decorator for ``func(args) -> int`` of ``copa experiment <name>`` (module docstring)."""

    def wrap(body: Callable) -> Callable:
        @functools.wraps(body)
        def run(args) -> int:
            prog = f"copa experiment {name}"
            with stop_on_signals():
                try:
                    return int(body(args) or 0)
                except Interrupted as stop:
                    print(interrupted_message(prog, args, stop), file=sys.stderr, flush=True)
                    args.stopped_by_signal = True  # experiments.cli exits at once (everything is written)
                    return stop.exit_code
                except (OutError, ExecutorError, UsageError, ConfigError) as err:
                    print(f"{prog}: {' '.join(str(err).split())}", file=sys.stderr)
                    return 2
                except TrialFailed as err:
                    out = getattr(args, "out", None)
                    where = ""
                    if out is not None and Path(out).is_dir():
                        (Path(out) / ERROR_FILE).write_text(err.traceback_text)
                        where = f" (traceback in {Path(out) / ERROR_FILE})"
                    print(f"{prog}: {err}{where}; finished trials are kept: fix it and rerun with --resume",
                          file=sys.stderr)
                    return 1

        return run

    return wrap


def interrupted_message(prog: str, args, stop: Interrupted) -> str:
    out = getattr(args, "out", None)
    lines = [f"{prog}: stopped by {stop.signame}"]
    if out is not None:
        if hasattr(stop, "kept_text"):
            lines[0] += f"; {stop.kept_text}"
        elif hasattr(stop, "kept"):
            lines[0] += f"; {stop.kept} of {stop.total} trials finished and kept in {out}"
        else:
            n = stored_count(Path(out))
            lines[0] += f"; {n} finished trial{'s' if n != 1 else ''} kept in {out}"
        lines.append(f"resume with: {resume_command(getattr(args, 'argv', sys.argv[1:]))}")
    return "\n".join(lines)
