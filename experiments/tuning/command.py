"""``copa experiment tune``: an Optuna study (TPE) of one method's weights on the paper's loss.

    copa experiment tune --method copa --trials 150 --scenarios 5 --out out/tune [--study copa]
                         [--storage URL] [--workers N | --scheduler tcp://HOST:8786] [--resume | --force]

The study lives in ``DIR/study.db`` (SQLite, nothing to set up) unless ``--storage`` names another
Optuna storage URL; this process asks and tells, the simulations run on the executor
(``experiments.tuning.study``). Outputs in DIR: ``<study>/trials.jsonl`` (every finished
simulation), ``<study>/best.yaml`` (updated whenever a trial improves on the best),
``<study>/trials.csv``, ``convergence.png`` and ``report.md`` (every study of the storage).

An existing study with trials is refused unless ``--resume`` (continue up to ``--trials`` complete
trials in total, with the same settings) or ``--force`` (delete the study and its simulations).
"""

from __future__ import annotations

import argparse
import math
import re
import time
import warnings
from pathlib import Path

from experiments.runner import experiment_command

STUDY_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
STORAGE_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+]*://")
DEFAULT_SEED = 1000  # tuning scenarios apart from compare's (seed 0), so the comparison is not tuned on


def study_name(text: str) -> str:
    if not STUDY_NAME.match(text):
        raise argparse.ArgumentTypeError(f"expected a name of letters, digits, '_', '.', '-' (<= 64), got {text!r}")
    return text


def storage_url(text: str) -> str:
    if not STORAGE_URL.match(text):
        raise argparse.ArgumentTypeError(f"expected an Optuna storage URL such as sqlite:///FILE, got {text!r}")
    if text.startswith("sqlite:///"):
        p = Path(text[len("sqlite:///"):])
        if p.is_dir():
            raise argparse.ArgumentTypeError(f"is a directory, expected an SQLite file: {str(p)!r}")
        if not p.parent.is_dir():
            raise argparse.ArgumentTypeError(f"no such directory for the SQLite file: {str(p.parent)!r}")
    return text


def register_tune(exp_sub: argparse._SubParsersAction) -> None:
    from common.cliargs import bounded
    from experiments.cliopts import (add_duration_option, add_executor_options, add_out_options, add_sim_options,
                                     add_weights_option, config_file, method_name, seed_value, trial_count)

    p = exp_sub.add_parser("tune", help="Optuna TPE study of a method's MPC weights on the paper's composite loss")
    p.add_argument("--method", type=method_name, required=True, help="method to tune: copa, coni, coni-poi or coni-pid (required)")
    p.add_argument("--trials", type=trial_count, default=150, metavar="N",
                   help="complete Optuna trials the study ends with, counting earlier ones on --resume (count, default: 150)")
    p.add_argument("--scenarios", type=bounded(int, 1, 1000, name="integer in [1, 1000]"), default=5, metavar="K",
                   help="shared random scenarios each trial is scored on (count, default: 5)")
    p.add_argument("--study", type=study_name, default=None, metavar="NAME",
                   help="study name in the storage (default: the method)")
    p.add_argument("--storage", type=storage_url, default=None, metavar="URL",
                   help="Optuna storage URL (default: sqlite:///DIR/study.db)")
    p.add_argument("--seed", type=seed_value, default=DEFAULT_SEED,
                   help=f"seed of the scenarios and of the sampler (integer >= 0, default: {DEFAULT_SEED}, apart from "
                        "compare's 0)")
    p.add_argument("--scenario", type=config_file, default="scenarios/random.yaml", metavar="FILE",
                   help="base scenario of the random scenarios (default: configs/scenarios/random.yaml, 120 s)")
    add_duration_option(p, "scenario")
    p.add_argument("--parallel-trials", type=bounded(int, 1, 10_000, name="integer in [1, 10000]"), default=None,
                   metavar="N", help="Optuna trials in flight at once (count, default: enough to fill the executor, "
                                     "ceil(capacity / K))")
    add_out_options(p, "study, its simulations and report")
    add_executor_options(p)
    add_sim_options(p)
    add_weights_option(p, several=False, help="base MPC config YAML of the method: its values centre the search ranges "
                       "and it is trial 0; the other fields stay as in it (default: configs/mpc/<method>.yaml)")
    p.set_defaults(func=run_tune)


def settings_of(args, base_cfg, space, never_visible_px: float) -> dict:
    from experiments.store import _plain
    from experiments.tuning.space import base_values, space_description

    return _plain({
        "method": args.method, "scenarios": args.scenarios, "seed": args.seed, "scenario": args.scenario,
        "duration_s": args.duration, "predictor": args.predictor, "ugv_motion": args.ugv_motion,
        "vehicle": args.vehicle, "sim_config": args.sim_config, "space": space_description(space),
        "base_params": base_values(args.method, base_cfg), "never_visible_px": never_visible_px,
    })


def open_study(args, name: str, storage: str, settings: dict, store):
    """The study to run (module docstring: refused / deleted / resumed / created)."""
    import numpy as np
    import optuna
    from optuna.exceptions import ExperimentalWarning

    from experiments.store import OutError, option_changes
    from experiments.tuning.report import SETTINGS_ATTR

    def sampler(n_existing: int):
        # seeded by (seed, trials so far): a resumed study does not redraw the points it drew before
        seed = int(np.random.SeedSequence([int(args.seed), int(n_existing)]).generate_state(1)[0])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ExperimentalWarning)
            return optuna.samplers.TPESampler(seed=seed, constant_liar=True, multivariate=True)

    if name in optuna.get_all_study_names(storage):
        study = optuna.load_study(study_name=name, storage=storage)
        n = len(study.trials)
        if args.force:
            optuna.delete_study(study_name=name, storage=storage)
            store.clear()
        elif n and not args.resume:
            raise OutError(f"study {name!r} in {storage} already has {n} trials: pass --resume to continue it up to "
                           f"--trials, or --force to start over (or another --study)")
        else:
            old = study.user_attrs.get(SETTINGS_ATTR)
            if old is not None and old != settings:
                raise OutError(f"--resume: study {name!r} was started with other settings "
                               f"({'; '.join(option_changes(old, settings))}); use the same options or --force")
            if old is not None:
                return optuna.load_study(study_name=name, storage=storage, sampler=sampler(n))
    elif len(store) and not (args.force or args.resume):
        raise OutError(f"--out {store.folder} holds {len(store)} simulations of an earlier study: "
                       "pass --resume to reuse them or --force to start over")
    elif args.force:
        store.clear()
    study = optuna.create_study(study_name=name, storage=storage, sampler=sampler(0), direction="minimize",
                                load_if_exists=True)
    study.set_user_attr(SETTINGS_ATTR, settings)
    study.enqueue_trial(settings["base_params"])  # trial 0: the base config
    return study


def best_header(args, name: str, number: int, loss: float) -> list[str]:
    return [f"copa experiment tune: study {name!r}, trial {number}, loss {loss:.6g} on {args.scenarios} scenarios "
            f"(seed {args.seed}, {args.scenario}, duration {args.duration or 'the scenario'} s)",
            "A full MPC config: pass it as --weights FILE (copa experiment compare / figure8 / ablation / tune, copa demo)"]


@experiment_command("tune")
def run_tune(args) -> int:
    import optuna
    from optuna.trial import TrialState

    from common.config import load_vehicle
    from experiments.cliopts import weights_by_method
    from experiments.executor import open_executor
    from experiments.interrupt import Interrupted
    from experiments.runner import progress_bar
    from experiments.store import ResultStore, write_run_file
    from experiments.trial import check_configs, load_base_scenario
    from experiments.tuning.report import SETTINGS_ATTR, rows_by_trial, write_best_yaml, write_report, write_trials_csv
    from experiments.tuning.space import apply, search_space
    from experiments.tuning.study import TuneSetup, run_study
    from sim.scenario import random_trial_scenario
    from uav_agent.control.config import MPCConfig, load_mpc_config

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out: Path = args.out
    name = args.study or args.method
    check_configs(args.vehicle, args.sim_config, args.ugv_motion)
    weights = weights_by_method(args.weights, [args.method])
    base_cfg = MPCConfig.model_validate(weights[args.method]) if weights else load_mpc_config(args.method)
    base = load_base_scenario(args.scenario, args.duration)
    scenarios = tuple(random_trial_scenario(base, k, args.seed).model_dump() for k in range(args.scenarios))
    cam = load_vehicle(args.vehicle).camera
    never_visible_px = math.hypot(cam.u_max_px, cam.v_max_px)
    try:
        space = search_space(args.method, base_cfg)
    except ValueError as err:
        from experiments.cliopts import UsageError

        raise UsageError(f"--weights: {err}") from None
    setup = TuneSetup(args.method, base_cfg, scenarios, args.vehicle, args.sim_config, args.predictor, args.ugv_motion,
                      never_visible_px)
    settings = settings_of(args, base_cfg, space, never_visible_px)
    out.mkdir(parents=True, exist_ok=True)
    storage = args.storage or f"sqlite:///{(out / 'study.db').resolve()}"
    folder = out / name
    K = args.scenarios
    with ResultStore(folder) as store:
        study = open_study(args, name, storage, settings, store)
        write_run_file(folder, getattr(args, "argv", []), {**settings, "storage": storage, "study": name})
        complete = lambda: study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))  # noqa: E731
        done0 = len(complete())
        best = [min((t.value for t in complete()), default=math.inf)]
        t0 = time.perf_counter()

        try:
            with open_executor(args.workers, args.scheduler) as ex:
                if ex.kind == "dask":
                    print(f"tune {name}: on {ex.describe()}", flush=True)
                with progress_bar() as progress:
                    bar = progress.add_task(f"tune {name} ({K} scenarios per trial)", total=args.trials,
                                            completed=min(done0, args.trials), last="")
                    count = [done0]

                    def on_told(t) -> None:
                        count[0] += 1
                        improved = t.loss < best[0]
                        if improved:
                            best[0] = t.loss
                            write_best_yaml(folder / "best.yaml", apply(args.method, base_cfg, t.params),
                                            best_header(args, name, t.number, t.loss))
                        text = f"#{t.number}: loss {t.loss:.3f}{' (new best)' if improved else ''}, best {best[0]:.3f}"
                        progress.update(bar, advance=1, last=text)
                        if not progress.console.is_terminal:
                            print(f"[{count[0]}/{args.trials}] {text}", flush=True)

                    run_study(study, setup, space, args.trials, ex, store, args.parallel_trials, on_told)
        except Interrupted as stop:
            stop.kept_text = (f"{len(complete())} of {args.trials} trials complete in study {name!r}, "
                              f"{len(store)} finished simulations kept in {folder}")
            raise
        wall = time.perf_counter() - t0
        trials = complete()
        if trials:
            b = min(trials, key=lambda t: t.value)
            write_best_yaml(folder / "best.yaml", apply(args.method, base_cfg, b.params),
                            best_header(args, name, b.number, b.value))
        write_trials_csv(folder / "trials.csv", study, rows_by_trial(folder, K), never_visible_px)
        studies = [optuna.load_study(study_name=s, storage=storage) for s in optuna.get_all_study_names(storage)]
        studies = [s for s in studies if SETTINGS_ATTR in s.user_attrs]
        from experiments.summary import provenance

        report = write_report(out, studies, provenance(args))
    print(f"tune {name}: {len(trials)} complete trials ({len(trials) - done0} in this run, {wall:.0f} s wall); "
          f"best loss {min((t.value for t in trials), default=math.nan):.4f}")
    print(f"wrote {folder}/best.yaml, {folder}/trials.csv, {out}/convergence.png, {report}")
    return 0
