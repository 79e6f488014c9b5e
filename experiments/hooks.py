"""Controller wrappers that record what a controller did, without touching the controller.

``StepHook(inner, on_step)`` is a ``common.interfaces.Controller`` that forwards ``reset``/``step``
to ``inner`` and calls ``on_step(obs, cmd, inner)`` after every step (e.g. to keep the MPC's
planned trajectory at a chosen time). Pass a factory that wraps the controller to
``sim.closed_loop.run_trial``.
"""

from __future__ import annotations

from typing import Any, Callable


class StepHook:
    def __init__(self, inner, on_step: Callable[[Any, Any, Any], None]) -> None:
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)
        self._on_step = on_step

    def reset(self, t_s: float) -> None:
        self.inner.reset(t_s)

    def step(self, obs):
        cmd = self.inner.step(obs)
        self._on_step(obs, cmd, self.inner)
        return cmd
