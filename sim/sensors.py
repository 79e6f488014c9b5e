"""From world truth to what a controller receives.

``relative_truth`` is the pure transform of the world truth (UAV in W, UGV in W, gimbal angle) into
the model's relative state in N (``common.model`` layout, quaternions **wxyz**):

    p_B_in_N = R_N_W (p_B_in_W - p_N_in_W)
    v_B_in_N = R_N_W (v_B_in_W - v_N_in_W) - Omega_N x p_B_in_N      (rate of p_B_in_N seen in N)
    q_N_B    = q_W_N^-1 (x) q_W_B                                      (sign chosen with w >= 0)
    ^C p_N   = common.model.target_in_camera_np(x),  (u_I, v_I) its pinhole projection (px)

It is also what the model-vs-plant test compares the model against.

``Sensors`` is the measurement model: white Gaussian noise and a pure delay (whole controller
periods) per channel (pose p, v, q; image u_I, v_I and the visibility flag; gimbal angle), the
visibility test of ``common.camera.Camera`` (depth >= z_min and inside the image), the image
coordinates holding the last seen values while the target is not visible, and the UGV-motion
messages (v_x, a_x, omega_z) sampled with noise at 50 Hz (or the UGV agent's odometry estimates,
``send_ugv`` / ``OdometryMotionSource``), delivered after a latency (``deliver_ugv``; the UAV
pipeline keeps the history its predictor reads).
Noise is drawn in a fixed order every call, so two runs with the same seed see the same noise
whatever the controller does.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.camera import Camera, project_point
from common.config import VehicleConfig
from common.interfaces import UGVMotion
from common.mathutil import norm
from common.model import IX_P, IX_Q, IX_THETA, IX_UI, IX_V, IX_VI, NX, ModelParams, target_in_camera_np
from common.rotations import quat_conj, quat_from_axis_angle, quat_from_yaw, quat_mul, rot_z
from sim.config import SimConfig
from sim.ugv import EncoderReading, UGVState, WheelEncoders
from uav_agent.pipeline import RelativeStateMeasurement


@dataclass(frozen=True)
class RelativeTruth:
    """x (13,): relative state in the ``common.model`` layout with (u_I, v_I) the projection of the
    pose (NaN when the target is not in front of the camera); p_N_in_C (3,) m; visible per
    ``Camera.is_visible``; horizontal_distance_m between UAV and UGV."""

    x: np.ndarray
    p_N_in_C: np.ndarray
    visible: bool
    horizontal_distance_m: float


def relative_state(
    p_B_in_W: np.ndarray,
    v_B_in_W: np.ndarray,
    q_W_B: np.ndarray,
    ugv: UGVState,
    gimbal_angle_rad: float,
    params: ModelParams,
) -> tuple[np.ndarray, np.ndarray]:
    """World truth -> (x (13,), p_N_in_C (3,)). p, v in m, m/s (W); q_W_B wxyz; angle rad."""
    R_N_W = rot_z(ugv.yaw_rad).T
    p = R_N_W @ (np.asarray(p_B_in_W, dtype=float) - ugv.p_N_in_W)
    w = ugv.omega_z  # Omega_N x p with Omega_N = [0, 0, w]
    v = R_N_W @ (np.asarray(v_B_in_W, dtype=float) - ugv.v_N_in_W) - np.array([-w * p[1], w * p[0], 0.0])
    q = quat_mul(quat_conj(quat_from_yaw(ugv.yaw_rad)), np.asarray(q_W_B, dtype=float))
    q = q / norm(q)
    if q[0] < 0.0:
        q = -q
    x = np.zeros(NX)
    x[IX_P], x[IX_V], x[IX_Q], x[IX_THETA] = p, v, q, gimbal_angle_rad
    p_C = target_in_camera_np(x, params)
    if p_C[2] > 1e-9:
        x[IX_UI], x[IX_VI] = project_point(p_C, params.fx_px, params.fy_px)
    else:
        x[IX_UI] = x[IX_VI] = math.nan
    return x, p_C


def relative_truth(
    p_B_in_W: np.ndarray,
    v_B_in_W: np.ndarray,
    q_W_B: np.ndarray,
    ugv: UGVState,
    gimbal_angle_rad: float,
    params: ModelParams,
    camera: Camera,
) -> RelativeTruth:
    """``relative_state`` plus the visibility flag and the horizontal UAV-UGV distance (m)."""
    x, p_C = relative_state(p_B_in_W, v_B_in_W, q_W_B, ugv, gimbal_angle_rad, params)
    d = float(math.hypot(p_B_in_W[0] - ugv.p_N_in_W[0], p_B_in_W[1] - ugv.p_N_in_W[1]))
    return RelativeTruth(x=x, p_N_in_C=p_C, visible=bool(camera.is_visible(p_C)), horizontal_distance_m=d)


def _delay_steps(latency_s: float, period_s: float) -> int:
    return int(round(latency_s / period_s))


class _DelayLine:
    """A pure delay of ``steps`` pushes; before it fills, the oldest value is returned."""

    def __init__(self, steps: int):
        self._buf: deque = deque(maxlen=steps + 1)

    def push(self, value):
        self._buf.append(value)
        return self._buf[0]


class Sensors:
    """The measurement model. Call ``sample_ugv(state)`` (or ``send_ugv``) at the UGV-motion rate,
    ``deliver_ugv(t_s)`` and ``observe(t_s, truth)`` once per controller period (in that order
    within a period)."""

    def __init__(self, vehicle: VehicleConfig, cfg: SimConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.rng = rng
        m = cfg.measurement
        period = cfg.rates.controller_period_s
        self._pose = _DelayLine(_delay_steps(m.pose_latency_s, period))
        self._image = _DelayLine(_delay_steps(m.image_latency_s, period))
        self._gimbal = _DelayLine(_delay_steps(m.gimbal_latency_s, period))
        self._last_uv = np.zeros(2)
        self._seen = False
        um = cfg.ugv_motion
        self._ugv_pending: deque[tuple[float, UGVMotion]] = deque()
        self._ugv_first: list[UGVMotion] = []  # the first message: delivered at once
        self._ugv_sent = False
        self._ugv_latency_s = _delay_steps(um.latency_s, period) * period
        self._eps = 1e-9

    # ------------------------------------------------------------------ UGV motion messages

    def sample_ugv(self, state: UGVState) -> UGVMotion:
        """Take a noisy (v_x, a_x, omega_z) sample stamped state.t_s; delivered after the latency.
        The first sample is delivered at once (a message received before the trial started)."""
        um = self.cfg.ugv_motion
        n = self.rng.standard_normal(3)
        msg = UGVMotion(
            stamp_s=state.t_s,
            v_x=state.v_x + um.v_x_sigma_m_s * n[0],
            a_x=state.a_x + um.a_x_sigma_m_s2 * n[1],
            omega_z=state.omega_z + um.omega_z_sigma_rad_s * n[2],
        )
        return self.send_ugv(msg)

    def send_ugv(self, msg: UGVMotion) -> UGVMotion:
        """Send a UGV-motion message stamped msg.stamp_s (e.g. the UGV agent's odometry estimate);
        delivered after the latency, the first one at once."""
        if not self._ugv_sent:
            self._ugv_first.append(msg)
            self._ugv_sent = True
        else:
            self._ugv_pending.append((msg.stamp_s + self._ugv_latency_s, msg))
        return msg

    def deliver_ugv(self, t_s: float) -> list[UGVMotion]:
        """The messages that arrive by t_s (latency elapsed), oldest first; each is returned once.
        The UAV pipeline keeps the history the predictor reads."""
        out = list(self._ugv_first)
        self._ugv_first.clear()
        while self._ugv_pending and self._ugv_pending[0][0] <= t_s + self._eps:
            out.append(self._ugv_pending.popleft()[1])
        return out

    # ------------------------------------------------------------------ relative state

    def measure(self, truth: RelativeTruth) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """A noisy, undelayed sample: (p, v, q wxyz), (u_I, v_I), theta, visible."""
        m = self.cfg.measurement
        n = self.rng.standard_normal(12)
        x = truth.x
        p = x[IX_P] + m.position_sigma_m * n[0:3]
        v = x[IX_V] + m.velocity_sigma_m_s * n[3:6]
        dtheta = m.attitude_sigma_rad * n[6:9]
        ang = float(np.linalg.norm(dtheta))
        q = x[IX_Q] if ang == 0.0 else quat_mul(x[IX_Q], quat_from_axis_angle(dtheta, ang))
        if q[0] < 0.0:
            q = -q
        uv = np.array([x[IX_UI], x[IX_VI]]) + m.image_sigma_px * n[9:11]
        theta = x[IX_THETA] + m.gimbal_sigma_rad * n[11]
        return np.concatenate([p, v, q]), uv, float(theta), truth.visible

    def observe(self, t_s: float, truth: RelativeTruth) -> RelativeStateMeasurement:
        """The measured relative state at t_s from the truth at t_s: each channel delayed by its
        latency (``truth`` perception's input to the UAV pipeline)."""
        pose_now, uv_now, theta_now, vis_now = self.measure(truth)
        pose = self._pose.push(pose_now)
        uv, visible = self._image.push((uv_now, vis_now))
        theta = self._gimbal.push(theta_now)
        if visible and np.all(np.isfinite(uv)):
            self._last_uv = uv
            self._seen = True
        else:
            visible = False
        x = np.zeros(NX)
        x[:10] = pose
        x[IX_UI], x[IX_VI] = self._last_uv
        x[IX_THETA] = theta
        return RelativeStateMeasurement(stamp_s=t_s, x=x, target_visible=bool(visible))


class OdometryMotionSource:
    """The UGV agent's estimator on the simulated wheel encoders (``ugv_motion.source: odometry``).

    ``update(reading)`` folds in each encoder reading (``ugv_agent.odometry.DiffDriveOdometry``,
    default settings, as ``copa predictor record-sim`` uses); ``latest`` is the newest valid
    estimate as a ``UGVMotion``. At construction the estimator runs for ``odometry_preroll_s`` on
    readings of the initial motion stamped before t = 0 (they advance ``encoders``), so a_x is
    past its warm-up when the trial starts."""

    def __init__(self, encoders: WheelEncoders, state0: UGVState, cfg: SimConfig):
        from dataclasses import replace

        from ugv_agent.odometry import DiffDriveOdometry

        self.odometry = DiffDriveOdometry(encoders.cfg)
        period = cfg.rates.controller_period_s
        read_dt = max(1, int(round(cfg.rates.controller_hz / cfg.rates.ugv_motion_hz))) * period
        n = max(2, int(math.ceil(cfg.ugv_motion.odometry_preroll_s / read_dt)) + 1)
        self.latest: UGVMotion | None = None
        for i in range(n):
            self.update(encoders.read(replace(state0, t_s=state0.t_s - (n - 1 - i) * read_dt), read_dt))
        if self.latest is None:
            raise ValueError(f"ugv_motion.odometry_preroll_s = {cfg.ugv_motion.odometry_preroll_s} s is shorter "
                             f"than the estimator's warm-up ({self.odometry.cfg.accel_warmup_s} s)")

    def update(self, reading: EncoderReading) -> UGVMotion | None:
        est = self.odometry.update(reading)
        if est.valid:
            self.latest = UGVMotion(stamp_s=est.stamp_s, v_x=est.v_x, a_x=est.a_x, omega_z=est.omega_z)
        return self.latest


class AutopilotSensor:
    """``tags`` perception: the autopilot's attitude q_W_B (wxyz) and body rates omega_B (rad/s,
    B) as the UAV agent reads them, with white noise and a pure delay (``autopilot:`` in
    configs/sim.yaml), one sample per controller period; and the gimbal's angle feedback with the
    ``measurement`` section's gimbal noise and latency. ``sample`` returns what arrives now:
    ((stamp_s, q_W_B, omega_B), (stamp_s, gimbal_angle)) — stamps are capture times."""

    def __init__(self, cfg: SimConfig, rng: np.random.Generator):
        self.cfg = cfg.autopilot
        self.gimbal_sigma_rad = cfg.measurement.gimbal_sigma_rad
        period = cfg.rates.controller_period_s
        self.rng = rng
        self._att = _DelayLine(_delay_steps(self.cfg.latency_s, period))
        self._gim = _DelayLine(_delay_steps(cfg.measurement.gimbal_latency_s, period))

    def sample(self, t_s: float, q_W_B: np.ndarray, omega_B: np.ndarray, gimbal_angle_rad: float):
        n = self.rng.standard_normal(7)
        dtheta = self.cfg.attitude_sigma_rad * n[0:3]
        ang = norm(dtheta)
        q = np.asarray(q_W_B, dtype=float)
        q = q if ang == 0.0 else quat_mul(q, quat_from_axis_angle(dtheta, ang))
        w = np.asarray(omega_B, dtype=float) + self.cfg.rate_sigma_rad_s * n[3:6]
        att = self._att.push((t_s, q / norm(q), w))
        gim = self._gim.push((t_s, float(gimbal_angle_rad) + self.gimbal_sigma_rad * n[6]))
        return att, gim
