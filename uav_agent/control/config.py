"""MPC configuration: one pydantic model shared by COPA and the three baselines.

The methods differ only by flags (``gimbal``, ``image_cost``, ``fov_constraint``,
``depth_constraint``) and weights; ``configs/mpc/<method>.yaml`` holds one file per method.

Units: weights are on squared errors in SI units (1/m^2, s^2/m^2, ...) except the image
states, whose weights are per px^2. Soft-constraint weights are per unit of violation (L1) and per
squared unit (quadratic) of the constraint's own unit (px, m, or quaternion component).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from common.config import CONFIG_DIR, StrictModel, load_config

MPC_CONFIG_DIR = CONFIG_DIR / "mpc"

METHOD_FILES = {
    "copa": "copa.yaml",
    "coni": "coni.yaml",
    "coni-poi": "coni_poi.yaml",
    "coni-pid": "coni_pid.yaml",
}

NonNeg = Field(ge=0.0)


class StateWeights(StrictModel):
    """Diagonal of Q, per state group. Attitude: the tilt components q_x, q_y of q_N_B (reference
    level) and, with ``yaw`` > 0, q_w and q_z against the yaw reference (``MPCConfig.yaw_reference``;
    (q_w, q_z) errors are ~ half the yaw error in rad)."""

    position: tuple[float, float, float] = Field((10.0, 10.0, 20.0), description="1/m^2")
    velocity: tuple[float, float, float] = Field((1.0, 1.0, 2.0), description="s^2/m^2")
    tilt: float = Field(5.0, ge=0.0, description="on q_x and q_y (dimensionless)")
    yaw: float = Field(0.0, ge=0.0, description="on q_w and q_z (dimensionless)")
    image: tuple[float, float] = Field((0.0, 0.0), description="on u_I, v_I, 1/px^2 (reference 0)")
    gimbal_angle: float = Field(0.0, ge=0.0, description="on theta, 1/rad^2 (reference 0)")

    @model_validator(mode="after")
    def _nonneg(self) -> "StateWeights":
        for name in ("position", "velocity", "image"):
            if any(w < 0 for w in getattr(self, name)):
                raise ValueError(f"{name} weights must be >= 0")
        return self


class ControlWeights(StrictModel):
    """Diagonal of R. Thrust is penalized relative to hover (T - g)."""

    thrust: float = Field(0.1, ge=0.0, description="s^4/m^2, on T - g")
    body_rate: tuple[float, float, float] = Field((0.5, 0.5, 0.5), description="s^2/rad^2")
    gimbal_rate: float = Field(0.5, ge=0.0, description="s^2/rad^2")

    @model_validator(mode="after")
    def _nonneg(self) -> "ControlWeights":
        if any(w < 0 for w in self.body_rate):
            raise ValueError("body_rate weights must be >= 0")
        return self


class SoftWeights(StrictModel):
    """Exact-penalty weights of the soft constraints: cost = l1 * s + quad * s^2, s >= 0.

    The L1 term makes the penalty exact (the constraint holds whenever it can and the L1 weight
    exceeds its multiplier); the small quadratic term keeps the QP strictly convex in s.
    """

    fov_l1: float = Field(2.0, gt=0.0, description="per px beyond |u_I| <= u_max, |v_I| <= v_max")
    fov_quad: float = Field(1e-3, gt=0.0, description="per px^2")
    depth_l1: float = Field(200.0, gt=0.0, description="per m below z_min")
    depth_quad: float = Field(100.0, gt=0.0, description="per m^2")
    tilt_l1: float = Field(500.0, gt=0.0, description="per unit of |q_x|, |q_y| beyond the bound")
    tilt_quad: float = Field(5000.0, gt=0.0, description="per unit^2")


class OSQPSettings(StrictModel):
    """Settings passed to osqp 1.x ``setup`` (names as OSQP spells them)."""

    eps_abs: float = Field(1e-3, gt=0.0)
    eps_rel: float = Field(1e-3, gt=0.0)
    eps_prim_inf: float = Field(1e-4, gt=0.0)
    eps_dual_inf: float = Field(1e-4, gt=0.0)
    max_iter: int = Field(200, ge=1)
    check_termination: int = Field(5, ge=0)
    warm_starting: bool = True
    polishing: bool = False
    adaptive_rho: bool = True
    adaptive_rho_interval: int = Field(10, ge=0, description="0: OSQP's automatic choice")
    rho: float = Field(0.1, gt=0.0)
    sigma: float = Field(1e-6, gt=0.0)
    alpha: float = Field(1.6, gt=0.0, lt=2.0)
    scaling: int = Field(
        15, ge=0, description="Ruiz iterations of the MPC's fixed scaling, computed once at start-up "
        "(OSQP itself runs with scaling=0: its own scaling is redone on every matrix update)")
    verbose: bool = False


class PIDGains(StrictModel):
    """Visual-servo PID on the gimbal (CoNi-PID): acts on the pitch-axis image error
    e = atan(v_I / f_y) (rad) and commands theta_dot = -(kp e + ki int(e) + kd de/dt) (rad/s)."""

    kp: float = Field(4.0, ge=0.0, description="1/s")
    ki: float = Field(0.5, ge=0.0, description="1/s^2")
    kd: float = Field(0.05, ge=0.0, description="dimensionless")
    integral_limit_rad_s: float = Field(0.5, ge=0.0, description="cap on |ki * int(e)|, rad/s")
    derivative_filter_s: float = Field(0.05, ge=0.0, description="first-order filter on de/dt")


class MPCConfig(StrictModel):
    """One method's MPC (and gimbal) configuration."""

    method: Literal["copa", "coni", "coni-poi", "coni-pid"] = "copa"
    horizon: int = Field(20, ge=2, le=200)
    dt_s: float = Field(0.1, gt=0.0)

    gimbal: Literal["mpc", "fixed", "pid"] = "mpc"
    image_cost: bool = True
    fov_constraint: bool = True
    depth_constraint: bool = True
    tilt_constraint: bool = True

    thrust_min_mps2: float | None = Field(
        None, gt=0.0, description="None: g - accel_max of the vehicle"
    )
    thrust_max_mps2: float | None = Field(
        None, gt=0.0, description="None: min(g + accel_max, thrust_max of the vehicle)"
    )
    fixed_gimbal_angle_deg: float = Field(0.0, description="camera angle when gimbal == 'fixed'")
    yaw_reference: Literal["none", "face_target"] = Field(
        "none", description="'face_target': body x_B toward N's origin along the reference (the "
        "pitch gimbal can then reach the target); 'none': yaw reference 0 in N")
    yaw_reference_min_distance_m: float = Field(
        0.3, gt=0.0, description="face_target: closer than this horizontally, the yaw is held")

    Q: StateWeights = StateWeights()
    R: ControlWeights = ControlWeights()
    terminal_scale: float = Field(5.0, ge=0.0, description="Q_final = terminal_scale * Q")
    soft: SoftWeights = SoftWeights()
    osqp: OSQPSettings = OSQPSettings()
    pid: PIDGains = PIDGains()

    init_iterations: int = Field(3, ge=1, description="SQP iterations on a cold start")
    cold_max_iter: int = Field(4000, ge=1, description="osqp max_iter on a cold start")
    max_shift_fallbacks: int = Field(
        5, ge=0, description="consecutive QP failures answered by the shifted plan before hover"
    )
    hover_level_gain: float = Field(
        3.0, ge=0.0, description="hover fallback: body rate (rad/s) per unit of tilt (sin of the "
        "tilt angle) towards level")
    accept_max_iter: bool = Field(
        False, description="use an iterate that hit osqp max_iter instead of falling back"
    )
    image_clip_px: float = Field(
        2000.0, gt=0.0, description="|u_I|, |v_I| of x0 are clipped to this (px)"
    )
    codegen: bool = Field(True, description="compile the linearization with gcc (else CasADi VM)")

    @model_validator(mode="after")
    def _consistent(self) -> "MPCConfig":
        if self.gimbal != "mpc" and self.fov_constraint:
            # a camera the MPC cannot move may still be constrained, but none of the paper's
            # baselines does that; flag it so a typo in a YAML does not go unnoticed
            raise ValueError("fov_constraint needs gimbal == 'mpc' (the paper's baselines have none)")
        return self


def mpc_config_path(method: str) -> Path:
    try:
        return MPC_CONFIG_DIR / METHOD_FILES[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; expected one of {sorted(METHOD_FILES)}") from None


def load_mpc_config(method_or_path: str | Path) -> MPCConfig:
    """Load ``configs/mpc/<method>.yaml`` by method name ('copa', 'coni', 'coni-poi', 'coni-pid')
    or an explicit YAML path."""
    s = str(method_or_path)
    if s in METHOD_FILES:
        return load_config(mpc_config_path(s), MPCConfig)
    return load_config(method_or_path, MPCConfig)
