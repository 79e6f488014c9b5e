"""A rich progress bar over simulated time, for single long runs."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


@contextmanager
def sim_progress(description: str, duration_s: float) -> Iterator[Callable[[float], None]]:
    """Yields on_step(t_s) that advances the bar to simulated time t_s (cheap to call every step)."""
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.0f} s sim"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    ) as progress:
        task = progress.add_task(description, total=duration_s)
        last = [0.0]

        def on_step(t_s: float) -> None:
            if t_s - last[0] >= 0.5 or t_s >= duration_s:
                last[0] = t_s
                progress.update(task, completed=min(t_s, duration_s))

        yield on_step
        progress.update(task, completed=duration_s)
