"""Scenarios: YAML files in ``configs/scenarios/`` (schema: ``configs/scenarios/README.md``).

A scenario fixes everything a trial needs apart from the controller: duration, seed, the UGV's
motion (random commands every ``command_period_s`` drawn from the seed, or a script), the
reference relative trajectory of B in N (circle, standard or eccentric figure-8), and the initial
condition (UAV on the reference start with the UGV's velocity, gimbal pointed at the target,
optional random perturbation drawn from the seed).

The seed feeds independent streams (``numpy.random.SeedSequence(seed).spawn``): UGV commands,
initial perturbation, sensor noise, encoder noise; so trial j is the same for every method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, model_validator

from common.config import StrictModel, VehicleConfig, load_config
from common.reference import FIGURE8_SCALES_M, CircleReference, CircleSpec, Figure8Reference, Figure8Spec, ReferenceSpec  # noqa: F401 - schema parts
from common.rotations import quat_from_yaw, rot_z



class ScriptedCommand(StrictModel):
    """From t_s on, command speed_m_s and yaw_rate_rad_s (the plant's limits then apply)."""

    t_s: float = Field(ge=0.0)
    speed_m_s: float
    yaw_rate_rad_s: float


class _MotionBase(StrictModel):
    """What both kinds of UGV motion share: the plant's grip limit (``sim.ugv.UGVPlant``)."""

    lateral_accel_limit_m_s2: float | None = Field(
        3.0, gt=0.0,
        description="grip: |v_x omega_z| <= this (m/s^2, the yaw rate is cut at speed); null: no grip limit "
                    "(|omega_z| <= yaw_rate_max at any speed). Not in the paper; 3.0 = the UGV's accel_max_m_s2, "
                    "as the plant had it before it was an option")


class ScriptedMotion(_MotionBase):
    kind: Literal["scripted"]
    commands: list[ScriptedCommand] = Field(min_length=1)

    @model_validator(mode="after")
    def _check_times(self) -> "ScriptedMotion":
        ts = [c.t_s for c in self.commands]
        if ts[0] != 0.0:
            raise ValueError("the first command must be at t_s = 0")
        if any(b <= a for a, b in zip(ts, ts[1:])):
            raise ValueError("command times must be strictly increasing")
        return self


class RandomMotion(_MotionBase):
    """New (speed, yaw rate) commands drawn uniformly every command_period_s from the seed."""

    kind: Literal["random"]
    command_period_s: float = Field(10.0, gt=0.0)
    speed_range_m_s: tuple[float, float] = (0.0, 10.0)
    yaw_rate_range_rad_s: tuple[float, float] = (-1.0, 1.0)

    @model_validator(mode="after")
    def _check_ranges(self) -> "RandomMotion":
        for name in ("speed_range_m_s", "yaw_rate_range_rad_s"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"{name}: low end above high end")
        return self


UGVMotionSpec = Annotated[Union[RandomMotion, ScriptedMotion], Field(discriminator="kind")]


class PerturbationSpec(StrictModel):
    """1-sigma Gaussian perturbation of the initial UAV state, drawn from the seed."""

    position_sigma_m: float = Field(0.0, ge=0.0, description="per axis")
    velocity_sigma_m_s: float = Field(0.0, ge=0.0, description="per axis")
    yaw_sigma_deg: float = Field(0.0, ge=0.0)
    gimbal_sigma_deg: float = Field(0.0, ge=0.0)


class InitialSpec(StrictModel):
    """UGV start pose and speed; UAV yaw relative to N. The UAV starts at the reference's p(0)
    with the reference's v(0) on top of the UGV's motion, level, at hover thrust, with the gimbal
    pointed at the target."""

    ugv_position_m: tuple[float, float] = (0.0, 0.0)
    ugv_yaw_deg: float = 0.0
    ugv_speed_m_s: float = 0.0
    uav_yaw_in_N_deg: float = 0.0
    perturbation: PerturbationSpec = PerturbationSpec()


class Scenario(StrictModel):
    name: str
    duration_s: float = Field(gt=0.0)
    seed: int = Field(0, ge=0)
    ugv_motion: UGVMotionSpec
    reference: ReferenceSpec
    initial: InitialSpec = InitialSpec()

    def build_reference(self) -> CircleReference | Figure8Reference:
        """The ``common.reference`` object handed to the controller factory and the metrics."""
        return self.reference.build()

    def streams(self) -> dict[str, np.random.Generator]:
        """Independent generators for 'ugv_commands', 'initial', 'sensors', 'encoders', 'camera',
        'autopilot' (new names go at the end: the earlier streams stay as they were)."""
        names = ("ugv_commands", "initial", "sensors", "encoders", "camera", "autopilot")
        seqs = np.random.SeedSequence(self.seed).spawn(len(names))
        return {n: np.random.default_rng(s) for n, s in zip(names, seqs)}

    def ugv_schedule(self) -> list[tuple[float, float, float]]:
        """[(t_s, speed_m_s, yaw_rate_rad_s), ...] sorted by time, first at t = 0."""
        m = self.ugv_motion
        if isinstance(m, ScriptedMotion):
            return [(c.t_s, c.speed_m_s, c.yaw_rate_rad_s) for c in m.commands]
        rng = self.streams()["ugv_commands"]
        n = max(1, math.ceil(self.duration_s / m.command_period_s))
        speeds = rng.uniform(*m.speed_range_m_s, n)
        rates = rng.uniform(*m.yaw_rate_range_rad_s, n)
        return [(i * m.command_period_s, float(speeds[i]), float(rates[i])) for i in range(n)]


def ugv_command_at(schedule: list[tuple[float, float, float]], t_s: float) -> tuple[float, float]:
    """The (speed, yaw rate) command of a schedule in force at t_s."""
    cmd = schedule[0]
    for entry in schedule:
        if entry[0] <= t_s + 1e-9:
            cmd = entry
        else:
            break
    return cmd[1], cmd[2]


@dataclass(frozen=True)
class InitialState:
    """World-frame start of a trial: UGV pose/speed; UAV p (3,) m, v (3,) m/s, q_W_B wxyz; gimbal
    angle (rad)."""

    ugv_position_m: tuple[float, float]
    ugv_yaw_rad: float
    ugv_speed_m_s: float
    p_B_in_W: np.ndarray
    v_B_in_W: np.ndarray
    q_W_B: np.ndarray
    gimbal_angle_rad: float


def pointing_angle(p_B_in_N: np.ndarray, yaw_B_in_N_rad: float, p_C_in_B: np.ndarray) -> float:
    """Gimbal angle (rad) putting the target N on the optical axis's x_B-z_B plane for a level UAV:
    theta = atan2(d_x, -d_z) with d the camera-to-target vector in B (unclipped)."""
    d = rot_z(yaw_B_in_N_rad).T @ (-np.asarray(p_B_in_N, dtype=float)) - np.asarray(p_C_in_B, dtype=float)
    return math.atan2(d[0], -d[2])


def initial_state(scenario: Scenario, vehicle: VehicleConfig) -> InitialState:
    """The scenario's initial condition (perturbation drawn from the seed's 'initial' stream)."""
    ini = scenario.initial
    pert = ini.perturbation
    rng = scenario.streams()["initial"]
    n = rng.standard_normal(8)
    ref = scenario.build_reference()
    p_ref, v_ref = (a[0] for a in ref.sample(np.array([0.0])))
    yaw_N = math.radians(ini.ugv_yaw_deg)
    R_W_N = rot_z(yaw_N)
    # the UGV starts at constant speed, not turning: v_B_in_W = v_N + R_W_N v_ref
    v_N = ini.ugv_speed_m_s * np.array([math.cos(yaw_N), math.sin(yaw_N), 0.0])
    p_B_in_N = p_ref + pert.position_sigma_m * n[0:3]
    v_B_in_N = v_ref + pert.velocity_sigma_m_s * n[3:6]
    yaw_rel = math.radians(ini.uav_yaw_in_N_deg + pert.yaw_sigma_deg * n[6])
    p0 = np.array([ini.ugv_position_m[0], ini.ugv_position_m[1], 0.0])
    g = vehicle.gimbal
    gimbal_angle = pointing_angle(p_B_in_N, yaw_rel, np.asarray(g.p_C_in_B_m)) + math.radians(pert.gimbal_sigma_deg) * n[7]
    return InitialState(
        ugv_position_m=tuple(ini.ugv_position_m),
        ugv_yaw_rad=yaw_N,
        ugv_speed_m_s=ini.ugv_speed_m_s,
        p_B_in_W=p0 + R_W_N @ p_B_in_N,
        v_B_in_W=v_N + R_W_N @ v_B_in_N,
        q_W_B=quat_from_yaw(yaw_N + yaw_rel),
        gimbal_angle_rad=float(np.clip(gimbal_angle, g.angle_min_rad, g.angle_max_rad)),
    )


def random_trial_scenario(base: Scenario, trial_index: int, seed: int) -> Scenario:
    """The trial_index-th shared randomized scenario of an experiment seeded with ``seed``: the base
    scenario with a seed derived from (seed, trial_index), so the UGV commands, the initial
    perturbation and the noise are the same for every method and differ between trials."""
    if trial_index < 0:
        raise ValueError("trial_index must be non-negative")
    derived = int(np.random.SeedSequence([int(seed), int(trial_index)]).generate_state(1)[0])
    return base.model_copy(update={"name": f"{base.name}-{trial_index:03d}", "seed": derived})


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario YAML (a path, or a name relative to ``configs/``, e.g.
    ``scenarios/random.yaml``); an invalid field fails naming it."""
    return load_config(path, Scenario)


def figure8_variant(
    base: Scenario, shape: str, scale: str
) -> Scenario:
    """The base figure-8 scenario (same UGV motion, seed, rate, height) with the given shape
    ('standard' | 'eccentric') and scale ('small' | 'medium' | 'large' = A 1/2/3 m)."""
    if not isinstance(base.reference, Figure8Spec):
        raise ValueError("figure8_variant needs a scenario with a figure8 reference")
    ref = Figure8Spec.model_validate(
        {**base.reference.model_dump(), "shape": shape, "scale": scale, "amplitude_m": None}
    )
    return base.model_copy(update={"name": f"{base.name}-{shape}-{scale}", "reference": ref})
