"""The ask/tell loop: one process owns the Optuna study, the simulations run on the executor.

Each Optuna trial is one MPC config (``space.apply`` of the sampled parameters to the base config)
flown on the study's K shared scenarios, scored with ``loss.composite_loss``. Several trials are
in flight at once (enough to keep every executor slot busy: ceil(capacity / K), or
``in_flight``), and TPE samples them with ``constant_liar`` so they differ. Every finished
simulation is stored (``experiments.store``, key ``t<trial>/s<scenario>``) before its trial is
told, so:

- an interrupted study keeps its told trials (in the study) and the finished simulations of the
  trials in flight (in the store); those trials stay RUNNING in the study;
- resuming re-evaluates each RUNNING trial with its own parameters and number, reusing its stored
  simulations, then asks new trials until ``n_trials`` are complete: the count is exact;
- a lost worker loses only the simulations it was running; the executor runs them again.

Only one process may ask and tell a study at a time (the store's lock enforces it for a folder).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

from experiments.executor import Executor
from experiments.store import ResultStore, job_fingerprint
from experiments.trial import TrialJob, run_job
from experiments.tuning.loss import composite_loss
from experiments.tuning.space import apply

POLL_S = 0.2


@dataclass(frozen=True)
class TuneSetup:
    """What a study's simulations share: the method, its base MPC config, the K scenarios (dumps)."""

    method: str
    base_cfg: object  # MPCConfig
    scenarios: tuple  # sim.scenario.Scenario.model_dump() each
    vehicle_path: str = "vehicle.yaml"
    sim_path: str = "sim.yaml"
    predictor: str = "zoh"
    ugv_motion: str | None = None
    never_visible_px: float = 400.0  # loss term of a trial that never saw the target (image half-diagonal)

    def job(self, params: dict, k: int) -> TrialJob:
        cfg = apply(self.method, self.base_cfg, params)
        return TrialJob(self.method, self.scenarios[k], k, self.vehicle_path, self.sim_path, keep_uv=False,
                        tag=f"s{k:03d}", predictor=self.predictor, ugv_motion=self.ugv_motion,
                        mpc=cfg.model_dump(mode="json"))


def sim_key(number: int, k: int) -> str:
    return f"t{number:05d}/s{k:03d}"


@dataclass
class _InFlight:
    params: dict
    rows: dict = field(default_factory=dict)  # scenario index -> row


@dataclass
class Told:
    number: int
    loss: float
    terms: dict
    params: dict


def run_study(study, setup: TuneSetup, space: dict, n_trials: int, executor: Executor, store: ResultStore,
              in_flight: int | None = None, on_told: Callable[[Told], None] | None = None) -> int:
    """Run ``study`` until it has ``n_trials`` COMPLETE trials (module docstring); returns how many
    trials this call told. ``on_told`` is called after each tell."""
    from optuna.trial import TrialState

    K = len(setup.scenarios)
    active: dict[int, _InFlight] = {}
    tasks: dict[int, tuple[int, int, str, str]] = {}  # executor task -> (trial, scenario, key, fingerprint)
    complete = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    told = 0

    def start(number: int, params: dict) -> None:
        a = active[number] = _InFlight(dict(params))
        for k in range(K):
            job = setup.job(params, k)
            key = sim_key(number, k)
            fp = job_fingerprint(run_job, job, (job.vehicle_path, job.sim_path))
            if store.finished(key, fp):
                a.rows[k] = store.scalars(key)
            else:
                tasks[executor.submit(run_job, job)] = (number, k, key, fp)

    def finish_ready() -> None:
        nonlocal complete, told
        for number in [n for n, a in active.items() if len(a.rows) == K]:
            a = active.pop(number)
            loss, terms = composite_loss([a.rows[k] for k in range(K)], setup.never_visible_px)
            study.tell(number, loss)
            complete += 1
            told += 1
            if on_told is not None:
                on_told(Told(number, loss, terms, a.params))

    def slots() -> int:
        return in_flight if in_flight else max(1, math.ceil(executor.capacity() / K))

    # trials left RUNNING by an interrupted run: finish them (as many as still needed), fail the rest
    for t in sorted(study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)), key=lambda t: t.number):
        if complete + len(active) < n_trials:
            start(t.number, t.params)
        else:
            study.tell(t.number, state=TrialState.FAIL)
    finish_ready()
    while True:
        while len(active) < slots() and complete + len(active) < n_trials:
            t = study.ask(space)
            start(t.number, t.params)
            finish_ready()
        if not active:
            return told
        for d in executor.poll(POLL_S):
            number, k, key, fp = tasks.pop(d.task)
            if d.error is not None:
                from experiments.runner import TrialFailed

                raise TrialFailed(key, d.error)
            store.add(key, fp, d.value)
            active[number].rows[k] = store.scalars(key)
        finish_ready()
