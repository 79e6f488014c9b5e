"""``copa experiment ablation``: COPA with ZOH against COPA with the TCN (paper, "Ablation Study").

Trials: ``--trials`` shared randomized scenarios (``sim.scenario.random_trial_scenario`` of
``scenarios/random.yaml``: new UGV speed and yaw-rate commands every 10 s, 1 m relative circle),
each flown twice, with the ZOH and with the TCN predictor: paired by construction (same UGV
commands, initial perturbation and noise).

Statistics (``stats``): successes of each; the discordant pairs (one succeeds, the other not) and
the continuity-corrected McNemar test chi2 = (|b - c| - 1)^2 / (b + c), 1 degree of freedom; mean
RMSE (Out-of-Range trials excluded, as ``experiments.summary.method_summary``).

Per trial the worker (``jobs``) also measures, for each command change of the schedule (a
"motion change" at t_c with |dv_x| and |dw_z| the commanded speed and yaw-rate steps, after the
envelope's clipping): the maximum tracking error in [t_c, t_c + error_window_s] and the peak
|pitch rate| and |roll rate| (body rates, FLU y and x) in [t_c, t_c + rate_window_s] (2 s).
Figures (``figures``, ``transition``):

- ``ablation_panels.png``: (a) paired reduction (ZOH - TCN) of the post-change maximum error,
  binned by |dv_x| and |dw_z|; (b) exceedance rate of the trial's maximum error at 0.6/0.8/1.0 m;
  (c), (d) peak pitch- and roll-rate differences (ZOH - TCN) within 2 s of a change;
- ``transition.png`` (``--no-transition`` skips it): one scripted deceleration-and-turn: the TCN's
  and ZOH's predictions of a_x and w_z against the truth, the MPC-planned pitch over the horizon,
  and the UGV trajectories the two predictions imply.

Outputs (``command``): ``summary.json``, ``trials.csv``, ``events.csv``, the PNGs, ``report.md``,
and the stored trials (``trials.jsonl``, ``experiments.store``).
"""

from experiments.ablation.command import register_ablation, run_ablation
from experiments.ablation.figures import ablation_panels
from experiments.ablation.jobs import AblationJob, build_jobs, describe, job_key, run_ablation_job
from experiments.ablation.report import report
from experiments.ablation.stats import (EXCEEDANCE_THRESHOLDS_M, PREDICTOR_PAIR, event_exceedance, event_stats, mcnemar,
                                        motion_changes, paired_events, summarize)
from experiments.ablation.transition import TRANSITION_SCENARIO, fly_transition, transition_figure

__all__ = [
    "AblationJob", "EXCEEDANCE_THRESHOLDS_M", "PREDICTOR_PAIR", "TRANSITION_SCENARIO", "ablation_panels", "build_jobs",
    "describe", "event_exceedance", "event_stats", "fly_transition", "job_key", "mcnemar", "motion_changes",
    "paired_events", "register_ablation", "report", "run_ablation", "run_ablation_job", "summarize",
    "transition_figure",
]
