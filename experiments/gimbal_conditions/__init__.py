"""``copa experiment gimbal-conditions``: the paper's real-world gimbal-compensation test
(Fig. realworld_exp1), in simulation.

COPA flies four conditions (``experiments.paper.GIMBAL_CONDITIONS``, from the paper's text): the
UGV on a circle at omega_ugv, the UAV on a relative circle of r_rel at omega_rel —
(a) 0.5 rad/s, 0.5 rad/s, 1 m; (b) omega_rel 0.9 rad/s; (c) also omega_ugv 0.8 rad/s; (d) also
r_rel 1.8 m. The UGV's speed (1 m/s by default: r_ugv 2 m in (a), (b), 1.25 m in (c), (d)), the
height (2 m) and the senses of rotation (both counter-clockwise) are not in the paper: the base
scenario ``configs/scenarios/gimbal_conditions.yaml`` fixes them (``conditions``).

Per condition (``conditions.condition_stats``): peak body pitch, the gimbal angle's range and
whether it reaches the servo's +-83 deg, vertical-FOV exits (frames, episodes, time), visibility,
RMSE; beside the paper's (c) 43 deg / 83 deg, (d) 33 deg / 83 deg, no vertical-FOV exit.

Outputs (``command``): ``summary.json`` (``conditions``, ``paper``, ``envelope``, ``config``,
``provenance``), ``trials.csv``, ``report.md``, ``gimbal_conditions.png`` (``figures``), and the
stored trials (``trials.jsonl``, ``arrays/``; ``--resume`` / ``--force`` as every experiment).
"""

from experiments.gimbal_conditions.command import register_gimbal_conditions, run_gimbal_conditions
from experiments.gimbal_conditions.conditions import (ConditionJob, condition_scenario, condition_stats, fov_exits,
                                                       pitch_rad, run_condition_job, ugv_circle)

__all__ = ["ConditionJob", "condition_scenario", "condition_stats", "fov_exits", "pitch_rad",
           "register_gimbal_conditions", "run_condition_job", "run_gimbal_conditions", "ugv_circle"]
