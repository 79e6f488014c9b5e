"""MPC configuration: one pydantic model shared by COPA and the three baselines.

The methods differ only by flags (``gimbal``, ``image_cost``, ``fov_constraint``,
``depth_constraint``) and weights; ``configs/mpc/<method>.yaml`` holds one file per method.

What the OCP holds hard and what soft (``uav_agent/control/mpc.py`` has the rows):

* hard (QP bounds, met to OSQP's tolerance in each row's own unit, see :class:`QPUnits`):
  dynamics and x0; thrust T in [thrust_min, T/W g] (the airframe's thrust-to-weight); body rates
  |Omega_B,i| <= body_rate_max (1 rad/s); gimbal rate and angle range. These are physical limits
  a plan must never exceed, and they are boxes on single variables, so they are always feasible.
* soft, exact penalty l1 * s + quad * s^2 (s >= 0 a slack per row and stage): the FOV and depth
  rows, the height floor and height barrier, and the envelope (world speed <= speed_max, world
  acceleration <= accel_max). Soft because each can be infeasible from the measured state (the
  target already outside the image, a UAV already below the floor, tilted beyond the envelope, a
  UGV that itself accelerates faster than the envelope); a hard row there would make the QP
  infeasible and drop the controller into its fallback exactly when it is needed. The L1 term
  makes the penalty exact (the row holds whenever it can and its L1 weight exceeds the row's
  multiplier); the small quadratic term keeps the QP strictly convex in s and makes large
  violations progressively dearer.

Priorities follow from the L1 weights (per unit of violation and stage): height floor and
barrier >> envelope > tracking, so a UAV that falls behind gives up distance, not height.

Units: weights are on squared errors in SI units (1/m^2, s^2/m^2, ...) except the image
states, whose weights are per px^2. Soft-constraint weights are per unit of violation (L1) and per
squared unit (quadratic) of the constraint's own unit (px, m, m/s or m/s^2).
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
    """Exact-penalty weights of the soft constraints: cost = l1 * s + quad * s^2, s >= 0, per stage.

    The L1 term makes the penalty exact (the constraint holds whenever it can and the L1 weight
    exceeds its multiplier); the small quadratic term keeps the QP strictly convex in s.
    """

    fov_l1: float = Field(2.0, gt=0.0, description="per px beyond |u_I| <= u_max, |v_I| <= v_max")
    fov_quad: float = Field(1e-3, gt=0.0, description="per px^2")
    depth_l1: float = Field(200.0, gt=0.0, description="per m below z_min")
    depth_quad: float = Field(100.0, gt=0.0, description="per m^2")
    floor_l1: float = Field(2000.0, gt=0.0, description="per m of height in N below height_floor_m")
    floor_quad: float = Field(1000.0, gt=0.0, description="per m^2")
    barrier_l1: float = Field(500.0, gt=0.0, description="per m/s^2 of vertical acceleration below "
                              "the height barrier's bound (see MPCConfig.height_barrier_rate)")
    barrier_quad: float = Field(50.0, gt=0.0, description="per (m/s^2)^2")
    accel_l1: float = Field(30.0, gt=0.0, description="per m/s^2 of world acceleration beyond the "
                            "envelope (each of its horizontal and vertical rows)")
    accel_quad: float = Field(5.0, gt=0.0, description="per (m/s^2)^2")
    speed_l1: float = Field(30.0, gt=0.0, description="per m/s of world speed above speed_max")
    speed_quad: float = Field(5.0, gt=0.0, description="per (m/s)^2")


class QPUnits(StrictModel):
    """Characteristic magnitude of each QP variable and row, in its own unit: the fixed scaling.

    A variable is divided by its unit and a row by the unit of its quantity, so the scaled QP is
    O(1) everywhere and OSQP's absolute tolerance eps_abs means eps_abs * unit in each row's own
    unit (gimbal angle 0.1 rad * 1e-3 = 1e-4 rad, position 1e-3 m, image f * 1e-3 ~ 0.24 px). The
    image states use the focal lengths (normalized image coordinates), not a field here.
    """

    position_m: float = Field(1.0, gt=0.0)
    velocity_m_s: float = Field(1.0, gt=0.0)
    quaternion: float = Field(1.0, gt=0.0)
    gimbal_angle_rad: float = Field(0.1, gt=0.0, description="the gimbal angle's unit (its state, "
                                    "dynamics and bound rows): a tolerance of 1e-4 rad")
    thrust_m_s2: float = Field(9.81, gt=0.0)
    body_rate_rad_s: float = Field(1.0, gt=0.0)
    gimbal_rate_rad_s: float = Field(1.0, gt=0.0)
    depth_m: float = Field(1.0, gt=0.0)
    height_m: float = Field(1.0, gt=0.0)
    accel_m_s2: float = Field(3.0, gt=0.0, description="envelope and barrier rows")
    speed_m_s: float = Field(10.0, gt=0.0)


class OSQPSettings(StrictModel):
    """Settings passed to osqp 1.x ``setup`` (names as OSQP spells them)."""

    eps_abs: float = Field(1e-3, gt=0.0, description="in the scaled QP: eps_abs * QPUnits in each row's unit")
    eps_rel: float = Field(
        5e-4, ge=0.0, description="relative part: a row's tolerance is (eps_abs + eps_rel * M) * its "
        "unit, M the largest scaled row value (~15: the gimbal angle's range in its 0.1 rad unit), "
        "so ~1e-3 rad on the gimbal angle, ~1 cm on position")
    max_primal_residual: float = Field(
        0.05, gt=0.0, description="an accepted QP solution's absolute primal residual (scaled QP: "
        "units of each row's QPUnits): guards the relative tolerance against an iterate that blew up")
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
    check_dualgap: bool = Field(
        False, description="OSQP 1.x's duality-gap test on top of the residuals (absolute in the "
        "scaled cost: off, the residual tests are the ones with a per-row meaning)")
    verbose: bool = False


class PIDGains(StrictModel):
    """Visual-servo PID on the gimbal (CoNi-PID): acts on the pitch-axis image error
    e = atan(v_I / f_y) (rad) and commands theta_dot = -(kp e + ki int(e) + kd de/dt) (rad/s)."""

    kp: float = Field(4.0, ge=0.0, description="1/s")
    ki: float = Field(0.5, ge=0.0, description="1/s^2")
    kd: float = Field(0.05, ge=0.0, description="dimensionless")
    integral_limit_rad_s: float = Field(0.5, ge=0.0, description="cap on |ki * int(e)|, rad/s")
    derivative_filter_s: float = Field(0.05, ge=0.0, description="first-order filter on de/dt")


class DisturbanceSettings(StrictModel):
    """Offset-free MPC (``uav_agent.control.disturbance``): the UAV's unmodelled acceleration (drag,
    wind, thrust mapping) estimated from the velocity residual and carried over the horizon."""

    enabled: bool = Field(False, description="estimate and compensate it (off: f_Psi as it is)")
    time_constant_s: float = Field(
        3.0, gt=0.0, le=60.0, description="low-pass of the velocity residual (s; 1 s lost compare trial 8 "
        "Out-of-FOV, 3 s flies all 30)")
    max_m_s2: float = Field(3.0, gt=0.0, le=20.0, description="cap on each axis of the estimate (m/s^2)")
    max_gap_s: float = Field(0.05, gt=0.0, le=1.0, description="across a longer gap between steps it is held, "
                             "not updated (s)")


class MPCConfig(StrictModel):
    """One method's MPC (and gimbal) configuration."""

    method: Literal["copa", "coni", "coni-poi", "coni-pid"] = "copa"
    horizon: int = Field(20, ge=2, le=200)
    dt_s: float = Field(0.1, gt=0.0)

    gimbal: Literal["mpc", "fixed", "pid"] = "mpc"
    image_cost: bool = True
    fov_constraint: bool = True
    depth_constraint: bool = True
    envelope_constraint: bool = Field(
        True, description="soft rows: world speed <= speed_max_m_s and world acceleration <= "
        "accel_max_m_s2 of the vehicle (the paper's envelope, every method)")
    height_constraint: bool = Field(
        True, description="soft rows: height floor and height barrier (height has priority over "
        "tracking)")

    envelope_vertical_m_s2: float | None = Field(
        None, gt=0.0, description="bound on the world vertical acceleration |a_z| (m/s^2); None: "
        "the vehicle's accel_max_m_s2. Horizontal and vertical are bounded apart, as PX4 does: "
        "holding height then never competes with horizontal tracking for one budget")
    height_floor_m: float = Field(
        1.0, gt=0.0, description="floor on the UAV's height in N (p_z >= floor, soft); keep it "
        "below the reference height")
    height_barrier_rate: float = Field(
        1.5, gt=0.0, description="lambda (1/s) of the height barrier a_z + 2 lambda v_z + "
        "lambda^2 (p_z - floor) >= 0 (soft): near the floor, or sinking towards it, the vertical "
        "thrust must hold at least g")

    thrust_min_m_s2: float | None = Field(
        None, gt=0.0, description="hard lower thrust bound; None: g - accel_max of the vehicle "
        "(never less than 70 % of hover: no free fall)"
    )
    thrust_max_m_s2: float | None = Field(
        None, gt=0.0, description="hard upper thrust bound; None: the airframe's thrust_to_weight * g"
    )
    fixed_gimbal_angle_deg: float = Field(0.0, description="camera angle when gimbal == 'fixed'")
    yaw_reference: Literal["none", "face_target"] = Field(
        "none", description="'face_target': body x_B toward N's origin along the reference (the "
        "pitch gimbal can then reach the target); 'none': yaw reference 0 in N")
    yaw_reference_min_distance_m: float = Field(
        0.3, gt=0.0, description="face_target: closer than this horizontally, the yaw is held")
    fov_margin_px: float = Field(
        0.0, ge=0.0, le=200.0, description="the soft FOV rows bound |u_I|, |v_I| this far inside the "
        "image border (px): a buffer for what the horizon's target-motion forecast misses")

    Q: StateWeights = StateWeights()
    R: ControlWeights = ControlWeights()
    terminal_scale: float = Field(5.0, ge=0.0, description="Q_final = terminal_scale * Q")
    soft: SoftWeights = SoftWeights()
    units: QPUnits = QPUnits()
    osqp: OSQPSettings = OSQPSettings()
    pid: PIDGains = PIDGains()
    disturbance: DisturbanceSettings = DisturbanceSettings()

    step_budget_ms: float | None = Field(
        None, gt=0.0, le=1000.0, description="wall-clock budget of one MPC step (ms): OSQP's time "
        "limit is what is left of it after the linearization, so a step never overruns the control "
        "period (the UAV agent sets 6 ms of its 10 ms: control.step_budget_ms in configs/uav.yaml). "
        "None: no time limit, only max_iter (the simulator's trials: deterministic whatever the load)")
    cold_step_budget_ms: float | None = Field(
        None, gt=0.0, le=1000.0, description="wall-clock budget of a cold-start step (ms; the first state, "
        "or after a hover fallback: a few SQP iterations from scratch, ~3 ms idle here for its first QP, "
        "5-10x that on a loaded machine): one late cycle instead of a hover that repeats itself "
        "(the UAV agent sets 30 ms: control.cold_step_budget_ms). None: step_budget_ms")
    ugv_speed_extrapolation_s: float = Field(
        0.1, ge=0.0, description="UGV speed for the envelope rows: the latest v_x carried forward by "
        "a_x * age, age capped at this (s; as the predictors do)")

    init_iterations: int = Field(3, ge=1, description="SQP iterations on a cold start")
    cold_max_iter: int = Field(4000, ge=1, description="osqp max_iter on a cold start")
    cold_resume_steps: int = Field(
        50, ge=0, description="consecutive steps whose cold start, stopped by the time limit, continues "
        "the previous one's OSQP iterate instead of starting over (the cold QP barely changes in a step; "
        "without it a machine on which no cold start fits step_budget_ms never solves); 0: start over")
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
