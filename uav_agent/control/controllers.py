"""Controllers implementing ``common.interfaces.Controller``: COPA and the paper's baselines.

All four share :class:`MPCController` (one relative-frame MPC core, :class:`MPCSolver`); they
differ by their ``configs/mpc/<method>.yaml`` flags:

========== ======== ========== ============== ==========================================
method     gimbal   image cost FOV/depth soft notes
========== ======== ========== ============== ==========================================
copa       mpc      yes        yes            gimbal angle/rate in the MPC
coni       fixed 0  no         no             body-fixed camera, image states decoupled
coni-poi   fixed 0  yes (POI)  no             PAMPC point-of-interest cost on u_I, v_I
coni-pid   pid      no         no             CoNi + visual-servo PID on the gimbal (v_I)
========== ======== ========== ============== ==========================================

Every method has the height floor and barrier and the envelope (``uav_agent/control/config.py``).
Each ``Command`` carries ``status`` (:class:`~uav_agent.control.status.MPCStatus`) and ``info``
{'timing_ms', 'osqp_iter', 'osqp_status' (OSQP's string), 'slack_max'}.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from common.config import VehicleConfig, load_vehicle
from common.interfaces import Command, Observation, UGVMotion
from common.mathutil import clamp, clip, norm
from common.model import IX_Q, IX_THETA, IX_UI, IX_VI, NX, consistent_image_state, ugv_speed_sequence
from common.reference import Reference
from common.rotations import yaw_of_quat
from uav_agent.control.config import MPCConfig, PIDGains, load_mpc_config
from uav_agent.control.disturbance import DisturbanceObserver
from uav_agent.control.mpc import MPCSolution, MPCSolver
from uav_agent.prediction.base import TargetMotionPredictor
from uav_agent.prediction.zoh import ZOHPredictor

METHODS = ("copa", "coni", "coni-poi", "coni-pid")

yaw_of = yaw_of_quat  # kept name (common.rotations.yaw_of_quat)


class MPCProblem(NamedTuple):
    """One MPC call's inputs, as ``MPCSolver.solve`` takes them (kept with ``record=True``)."""

    x0: np.ndarray
    x_ref: np.ndarray
    psi: np.ndarray
    elapsed_s: float | None
    ugv_speed: np.ndarray


def ugv_speed_horizon(history: Sequence[UGVMotion], t_s: float, psi: np.ndarray, dt_s: float,
                      max_extrapolation_s: float, speed_max_m_s: float) -> np.ndarray:
    """UGV speed v_x (m/s) at t_s + k dt, k = 0..H (H + 1,), for the envelope's world-speed rows:
    the latest sample's v_x carried to t_s by its a_x (age capped at max_extrapolation_s, as the
    predictors do), propagated with the predicted a_x of psi (H, 6) as
    ``common.model.target_motion_sequence`` does, and clipped to the UGV's own envelope
    +-speed_max_m_s (a ZOH forecast carries a_x on past it; the speed rows would then bind on a
    UGV speed that cannot happen and the plan would give up on the UGV). No history: at rest."""
    if len(history) == 0:
        return np.zeros(psi.shape[0] + 1)
    last = history[-1]
    age = min(max(float(t_s) - last.stamp_s, 0.0), max_extrapolation_s)
    v = ugv_speed_sequence(last.v_x + last.a_x * age, psi[:, 0], dt_s)
    return clip(v, -speed_max_m_s, speed_max_m_s)


def face_target_yaw(p_B_in_N_xy: np.ndarray, yaw0: float, min_distance_m: float) -> np.ndarray:
    """Yaw references (K,) that put N's origin in the x_B-z_B plane (the pitch gimbal's plane).

    The target may lie ahead or behind (the gimbal pitches both ways), so each reference takes
    the bearing's axis nearest the previous yaw, starting from yaw0: passing over the target then
    keeps the heading instead of asking for a 180 deg turn. Closer than min_distance_m (the
    bearing is undefined over the target) the previous yaw is held.
    """
    out = np.empty(p_B_in_N_xy.shape[0])
    prev = float(yaw0)
    for k, (px, py) in enumerate(p_B_in_N_xy):
        if px * px + py * py >= min_distance_m * min_distance_m:
            bearing = math.atan2(-py, -px)
            prev += (bearing - prev + math.pi / 2.0) % math.pi - math.pi / 2.0
        out[k] = prev
    return out


class GimbalPID:
    """Visual-servo PID on the gimbal pitch (CoNi-PID).

    Error e = atan(v_I / f_y) (rad, the angular offset of the target along the pitch axis; an
    increase of theta increases v_I, so theta_dot = -(kp e + ki int e + kd de/dt)). The output is
    clipped to the rate limit and stops at the angle limits; anti-windup by conditional
    integration (the integrator only moves when the output is not saturated in the direction of
    the error) and a clamp on |ki int e|. When the target is not visible the gimbal holds.
    """

    def __init__(self, gains: PIDGains, fy_px: float, theta_min: float, theta_max: float, rate_max: float):
        self.g = gains
        self.fy = fy_px
        self.theta_min, self.theta_max, self.rate_max = theta_min, theta_max, rate_max
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0  # ki * int(e), rad/s
        self.e_prev: float | None = None
        self.de_f = 0.0

    def step(self, v_I_px: float, visible: bool, theta: float, dt: float) -> float:
        if not visible or dt <= 0.0:
            self.e_prev = None
            return 0.0
        g = self.g
        e = math.atan2(v_I_px, self.fy)
        if self.e_prev is not None:
            raw = (e - self.e_prev) / dt
            a = dt / (g.derivative_filter_s + dt)
            self.de_f += a * (raw - self.de_f)
        self.e_prev = e
        unsat = -(g.kp * e + self.integral + g.kd * self.de_f)
        rate = min(max(unsat, -self.rate_max), self.rate_max)
        if (theta >= self.theta_max and rate > 0.0) or (theta <= self.theta_min and rate < 0.0):
            rate = 0.0
        saturated = rate != unsat
        # integrate unless saturated and the integration would push further into saturation
        d_int = g.ki * e * dt
        if not saturated or (unsat > rate and d_int > 0.0) or (unsat < rate and d_int < 0.0):
            lim = g.integral_limit_rad_s
            self.integral = min(max(self.integral + d_int, -lim), lim)
        return rate


class MPCController:
    """The MPC (plus, for CoNi-PID, the gimbal PID) as a ``Controller``.

    cfg: method config; vehicle: robots; reference: relative trajectory of B in N;
    predictor: target-motion predictor (default ZOH with the MPC's horizon and dt); the UGV's
    speed over the horizon (for the envelope's world speed) follows from the latest sample and
    the predicted a_x (:func:`ugv_speed_horizon`).
    ``record=True`` keeps every MPC problem (:class:`MPCProblem`) in ``self.problems`` so the
    benchmark can replay the same sequence through another solver (IPOPT).
    """

    def __init__(self, cfg: MPCConfig, vehicle: VehicleConfig, reference: Reference,
                 predictor: TargetMotionPredictor | None = None, name: str | None = None,
                 record: bool = False):
        self.name = name or cfg.method
        self.cfg = cfg
        self.vehicle = vehicle
        self.reference = reference
        self.solver = MPCSolver(cfg, vehicle)
        self.predictor = predictor or ZOHPredictor(cfg.horizon, cfg.dt_s)
        if self.predictor.horizon != cfg.horizon or abs(self.predictor.dt_s - cfg.dt_s) > 1e-12:
            raise ValueError("predictor horizon/dt must match the MPC's")
        b = self.solver.bounds
        gim = vehicle.gimbal
        self.pid = (GimbalPID(cfg.pid, vehicle.camera.fy_px, gim.angle_min, gim.angle_max, gim.rate_max)
                    if cfg.gimbal == "pid" else None)
        self._theta_range = (b.theta_min, b.theta_max) if cfg.gimbal == "fixed" else (gim.angle_min, gim.angle_max)
        H = cfg.horizon
        self._tk = np.arange(H + 1) * cfg.dt_s
        self._x_ref = np.zeros((H + 1, NX))
        self._x_ref[:, IX_Q.start] = 1.0  # level attitude; image centre 0; theta 0
        self.record = record
        self.problems: list[MPCProblem] = []
        self.last_solution: MPCSolution | None = None
        self._t_last: float | None = None
        ds = cfg.disturbance
        self.disturbance = (DisturbanceObserver(self.solver.params, cfg.dt_s, ds.time_constant_s, ds.max_m_s2,
                                                ds.max_gap_s) if ds.enabled else None)

    def reset(self, t_s: float = 0.0) -> None:
        self.solver.reset()
        self.predictor.reset()
        if self.pid is not None:
            self.pid.reset()
        self._t_last = None
        self.problems = []
        self.last_solution = None
        if self.disturbance is not None:
            self.disturbance.reset()

    def build_x0(self, obs: Observation) -> np.ndarray:
        """Measured state for the MPC: normalized quaternion, theta clamped into range (fixed
        camera: the fixed angle), image states from the pose projection when the target is not
        visible, clipped to ``image_clip_px``."""
        x0 = np.array(obs.x_rel, dtype=float)
        if x0.shape != (NX,):
            raise ValueError(f"x_rel must have shape ({NX},), got {x0.shape}")
        q = x0[IX_Q]
        nq = norm(q)
        x0[IX_Q] = q / nq if math.isfinite(nq) and nq > 1e-9 else np.array([1.0, 0.0, 0.0, 0.0])
        lo, hi = self._theta_range
        x0[IX_THETA] = clamp(x0[IX_THETA], lo, hi)
        if not obs.target_visible:
            x0 = consistent_image_state(x0, self.solver.params)
        clip_px = self.cfg.image_clip_px
        x0[IX_UI] = clamp(x0[IX_UI], -clip_px, clip_px)
        x0[IX_VI] = clamp(x0[IX_VI], -clip_px, clip_px)
        return x0

    def reference_horizon(self, t_s: float, q_N_B: np.ndarray | None = None) -> np.ndarray:
        """x_ref (H+1, 13) at t_s + k dt: reference position/velocity, level attitude (yawed toward
        N's origin with ``yaw_reference: face_target``), image centre, theta 0."""
        p, v = self.reference.sample(t_s + self._tk)
        x_ref = self._x_ref.copy()
        x_ref[:, 0:3] = p
        x_ref[:, 3:6] = v
        if self.cfg.yaw_reference == "face_target":
            yaw0 = 0.0 if q_N_B is None else yaw_of_quat(q_N_B)
            yaw = face_target_yaw(p[:, :2], yaw0, self.cfg.yaw_reference_min_distance_m)
            x_ref[:, IX_Q.start] = np.cos(yaw / 2.0)
            x_ref[:, IX_Q.start + 3] = np.sin(yaw / 2.0)
        return x_ref

    def step(self, obs: Observation) -> Command:
        x0 = self.build_x0(obs)
        x_ref = self.reference_horizon(obs.t_s, x0[IX_Q])
        psi = self.predictor.predict(obs.ugv_history, obs.t_s)
        v_ugv = ugv_speed_horizon(obs.ugv_history, obs.t_s, psi, self.cfg.dt_s, self.cfg.ugv_speed_extrapolation_s,
                                  self.vehicle.ugv.speed_max_m_s)
        elapsed = None if self._t_last is None else obs.t_s - self._t_last
        psi_target = psi  # the target's own motion: v_ugv above and the observer's model below use it
        if self.disturbance is not None:
            self.disturbance.update(obs.t_s, x0, obs.target_visible)
            psi = self.disturbance.apply(psi)
        if self.record:
            self.problems.append(MPCProblem(x0.copy(), x_ref, psi.copy(), elapsed, v_ugv.copy()))
        sol = self.solver.solve(x0, x_ref, psi, elapsed_s=elapsed, ugv_speed=v_ugv)
        self.last_solution = sol
        u0 = sol.u[0]
        if self.disturbance is not None:
            self.disturbance.applied(u0, psi_target[0])
        if self.cfg.gimbal == "mpc":
            gimbal_rate = float(u0[4])
        elif self.cfg.gimbal == "pid":
            dt = self.cfg.dt_s if elapsed is None else elapsed
            gimbal_rate = self.pid.step(float(obs.x_rel[IX_VI]), obs.target_visible, x0[IX_THETA], dt)
        else:
            gimbal_rate = 0.0
        self._t_last = obs.t_s
        info = {
            "timing_ms": sol.timing_ms,
            "osqp_iter": sol.iterations,
            "osqp_status": sol.osqp_status,  # OSQP's own status string
            "slack_max": sol.slack_max,
        }
        if self.disturbance is not None:
            info["disturbance_N_m_s2"] = self.disturbance.d_N.copy()
        return Command(
            thrust_m_s2=float(u0[0]),
            omega_B=np.array(u0[1:4], dtype=float),
            gimbal_rate=gimbal_rate,
            status=sol.status,
            info=info,
        )


def make_controller(method_name: str, reference: Reference, vehicle: VehicleConfig | None = None,
                    predictor: TargetMotionPredictor | None = None, cfg: MPCConfig | None = None,
                    record: bool = False) -> MPCController:
    """Controller for 'copa', 'coni', 'coni-poi' or 'coni-pid' with ``configs/mpc/<method>.yaml``
    (or ``cfg``), ``configs/vehicle.yaml`` (or ``vehicle``) and a ZOH predictor (or ``predictor``)."""
    if method_name not in METHODS:
        raise ValueError(f"unknown method {method_name!r}; expected one of {METHODS}")
    cfg = cfg if cfg is not None else load_mpc_config(method_name)
    vehicle = vehicle if vehicle is not None else load_vehicle()
    return MPCController(cfg, vehicle, reference, predictor, name=method_name, record=record)
