"""The relative-state estimator: an error-state EKF on ``common.model``'s f_Psi.

Why an error-state (multiplicative) EKF: the state holds a unit quaternion q_N_B, and (u_I, v_I)
are not free states but the projection of the pose. The filter keeps the model's 13-state x as
its nominal state (propagated by the model's own RK4, ``common.model.rk4_step``) and a 10-state
error [dp, dv, dphi, dtheta] (+3 acceleration-bias states) whose covariance is always well
defined (no quaternion-norm direction, no image states that duplicate the pose). A UKF would
need ~27 sigma-point propagations per step through the same RK4; an EKF with CasADi's exact
Jacobians needs one (~5 us of CasADi; a whole predict ~60 us, see README.md).

Predict: ``predict(t_s, u, psi)`` advances from the last predict time to t_s holding the command
u = [T (m/s^2), Omega_B (rad/s), theta_dot (rad/s)] and Psi = [a_N, Omega_N] (what the MPC used)
over that interval. With ``attitude.use_measured_rates`` the autopilot's measured body rates
replace the commanded ones (the plant's rate loop lags the command by ~40-50 ms; measured in
the tests: see README.md). Process noise enters through the model's input Jacobians (thrust,
body rates, gimbal rate, a_N, Omega_N); an optional bias b (m/s^2, in N) adds to the relative
acceleration (it enters the model as a_N - b: hover-thrust mismatch and drag). Where Psi's
Omega_N steps, the velocity takes the jump -dOmega_N x p (``euler_velocity_jump``): the paper's
-[beta]x p term, which f_Psi omits (``frame_angular_acceleration``).

Updates (all at their capture time, on the caller's clock):
* tag pose (``BundlePose``): used directly in C, h(x) = (R_C_N(x), p_N_in_C(x)) with
  R_C_N = R_C_B(theta) R_N_B^T, because the pose's covariance is given in C and the gimbal
  angle is a state: its uncertainty is then accounted for, and the tags correct it too.
  Residual [Log(R_meas R_hat^T), p_meas - p_hat] against the pose's 6x6 covariance.
* gimbal angle feedback: h(x) = theta.
* autopilot attitude: N's up axis in B, R_N_B^T e_z, against R_W_B^T e_z (roll and pitch
  relative to N while the UGV is level; yaw relative to N comes only from the tags). Its body
  rates are inputs (above), not measurements.
* (u_I, v_I) of the bundle centre (``BundlePose.uv_px``): the projection of the same PnP
  translation as the pose, so fusing both would count one measurement twice. It is fused only
  when the full pose is gated (e.g. a planar-PnP orientation flip or a bad depth leaves the
  bearing intact), behind its own gate, and counted (``uv_fallback``).

Delays: a short history of nodes (time, prior and posterior state and covariance, the inputs held
until the next node, the measurements fused there, and the Jacobians Phi of the propagation into
the node and F_upd = prod (I - K H) of its updates). A measurement stamped in the past gets a node
at its stamp (or shares one within ``node_merge_s``) and is fused there; its correction then
reaches the later nodes either linearly through A = F_upd Phi (``delayed_update: linear``, the
default: the later gains are held, ~2.5x cheaper) or by re-propagating them and re-fusing their
measurements (``refilter``: exact EKF re-filtering). Already-decided measurements are never
re-gated, so every counter counts a measurement once; out-of-order arrival works either way.
Measured body rates that arrive late change the inputs of later nodes: those are re-filtered.
Stamps older than ``history_s`` are rejected (``too_old``); stamps ahead of the last predict (up
to ``max_future_s``) wait for the predict that reaches them.

Divergence: a non-finite state, a per-axis sigma above the ``divergence`` bounds, too many tag
poses gated in a row (fewer if not even their bearing fits), too many gimbal readings gated in a
row, or a gap between predicts longer than ``max_predict_gap_s`` resets the
filter (status RESET, ``counters.resets``, ``reset_reason``); the next valid tag pose
re-initialises it. Initialisation: from the first valid tag pose and the gimbal angle at its
capture, velocity unknown (``init`` priors), then every measurement after it.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.linalg.lapack import dpotrf as _dpotrf

from common.camera import project_point
from common.config import VehicleConfig
from common.mathutil import norm
from common.model import IX_P, IX_Q, IX_THETA, IX_UI, IX_V, IX_VI, NP, NU, NX, ModelParams, target_in_camera_np
from common.rotations import R_C_B as np_R_C_B
from common.rotations import quat_to_rot, rot_to_quat, so3_log
from uav_agent.estimation.config import EstimatorConfig
from uav_agent.estimation.functions import (
    IE_P,
    IE_THETA,
    IE_V,
    NE_BASE,
    ErrorStateModel,
    euler_velocity_jump,
)
from uav_agent.estimation.types import EstimatorCounters, EstimatorStatus, RelativeEstimate
from uav_agent.perception.types import BundlePose

_E_Z = np.array([0.0, 0.0, 1.0])
_GRAVITY_HOVER_U = np.array([9.81, 0.0, 0.0, 0.0, 0.0])


@dataclass
class _Meas:
    """One measurement in the history. kind: 'tag' | 'tilt' | 'gimbal'; accepted: None until the
    gate decided; fallback: a gated tag pose whose (u_I, v_I) was fused."""

    kind: str
    stamp_s: float
    z: tuple
    accepted: bool | None = None
    fallback: bool = False


@dataclass
class _Node:
    """A history node at t: the inputs held from t to the next node (u_cmd, psi, and the measured
    rates ``omega`` stamped ``omega_stamp``), Omega_N of the interval before t, prior and
    posterior (s = [x (13), b (nb)], P)."""

    t: float
    u_cmd: np.ndarray
    psi: np.ndarray
    omega: np.ndarray | None = None
    omega_stamp: float = -math.inf
    omega_N_before: np.ndarray | None = None
    meas: list = field(default_factory=list)
    s_pri: np.ndarray | None = None
    P_pri: np.ndarray | None = None
    s: np.ndarray | None = None
    P: np.ndarray | None = None
    R_stack: tuple | None = None  # (number of accepted measurements, their block-diagonal R)
    Phi: np.ndarray | None = None  # d prior / d (previous node's posterior); None: an initial node
    F_upd: np.ndarray | None = None  # d posterior / d prior: the product of the (I - K H) applied


class RelativeStateEstimator:
    """Relative state x (13) of the UAV in the UGV frame N from tags, gimbal and autopilot.

    Call order per control cycle (any order works; this one costs least): ``predict(t, u, psi)``
    with the command applied since the last call, then the updates that arrived, then
    ``estimate()``. All stamps are seconds on the caller's clock; a measurement is never applied
    at its arrival time but at its stamp.
    """

    def __init__(self, cfg: EstimatorConfig, vehicle: VehicleConfig):
        self.cfg = cfg
        self.params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
        self.nb = 3 if cfg.accel_bias else 0
        self.ne = NE_BASE + self.nb
        self._p_C_in_B = np.asarray(self.params.p_C_in_B, dtype=float)
        self._depth_min_m = 0.25 * vehicle.camera.z_min_m
        pn = cfg.process_noise
        q_u = ([pn.thrust_m_s2_per_rt_hz ** 2] + [pn.body_rate_rad_s_per_rt_hz ** 2] * 3
               + [pn.gimbal_rate_rad_s_per_rt_hz ** 2])
        q_psi = [pn.ugv_accel_m_s2_per_rt_hz ** 2] * 3 + [pn.ugv_yaw_rate_rad_s_per_rt_hz ** 2] * 3
        self.model = ErrorStateModel(self.params, self.nb, q_u, q_psi, pn.accel_bias_m_s3_per_rt_hz ** 2)
        ini = cfg.init
        p0 = [ini.position_sigma_m] * 3 + [ini.velocity_sigma_m_s] * 3 + [ini.attitude_sigma_rad] * 3
        p0 += [ini.gimbal_sigma_rad] + [ini.accel_bias_sigma_m_s2] * self.nb
        self._P0 = np.diag(np.square(p0))
        tag = cfg.tag
        self._tag_floor = np.diag([tag.min_attitude_sigma_rad ** 2] * 3 + [tag.min_position_sigma_m ** 2] * 3)
        self._R_tilt = np.eye(3) * cfg.attitude.tilt_sigma_rad ** 2
        self._R_gimbal = np.array([[cfg.gimbal.sigma_rad ** 2]])
        self._R_uv = np.eye(2) * tag.uv_sigma_px ** 2
        self._H_gimbal = np.zeros((1, self.ne))
        self._H_gimbal[0, IE_THETA] = 1.0
        self._I = np.eye(self.ne)
        self._I3 = np.eye(3)
        self.reset()

    # ------------------------------------------------------------------ public API

    def reset(self) -> None:
        """Forget everything (history, counters, status): as constructed."""
        self._nodes: list[_Node] = []
        self._times: list[float] = []
        self._pending: list[_Meas] = []
        self._counts: dict[str, int] = {f: 0 for f in EstimatorCounters.__dataclass_fields__}
        self._last_seen_s = -math.inf
        self._last_tag_ok = False
        self._consecutive_gated = 0  # tag poses neither accepted nor fused as a bearing
        self._consecutive_pose_gated = 0  # tag poses not accepted (a bearing may have been fused)
        self._consecutive_gimbal_gated = 0
        self._reset_reason = ""
        self._in_reset = False
        self._held: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._last_uv = np.zeros(2)
        self._gimbal_readings: deque[tuple[float, float]] = deque(maxlen=64)
        self._last_u = _GRAVITY_HOVER_U.copy()
        self._last_psi = np.zeros(NP)

    def predict(self, t_s: float, u_cmd: np.ndarray, psi: np.ndarray) -> None:
        """Advance to t_s (s) holding u_cmd (5,) = [T m/s^2, Omega_B rad/s (3), theta_dot rad/s]
        and psi (6,) = [a_N m/s^2 (3), Omega_N rad/s (3)] since the previous predict.
        Non-finite or mis-shaped inputs are counted and the last valid ones held."""
        t_s = _as_float(t_s)
        u, psi = self._valid_inputs(u_cmd, psi)
        if not math.isfinite(t_s):
            self._counts["invalid_inputs"] += 1
            return
        if not self._nodes:
            self._append_node(t_s, u, psi)
            self._flush_pending()
            return
        last = self._nodes[-1]
        if t_s <= last.t + 1e-9:  # no time passed: these inputs hold from now on
            if t_s < last.t - 1e-9:  # the clock went back: ignored, counted
                self._counts["invalid_inputs"] += 1
                return
            last.u_cmd, last.psi = u, psi
            return
        if t_s - last.t > self.cfg.divergence.max_predict_gap_s:
            if last.s is not None:
                self._diverge(f"predict gap of {t_s - last.t:.3f} s")
            self._nodes, self._times = [], []
            self._append_node(t_s, u, psi)
            self._flush_pending()
            return
        last.u_cmd, last.psi = u, psi
        self._append_node(t_s, u, psi, inherit=last)
        first = len(self._nodes) - 1
        due = [m for m in self._pending if m.stamp_s <= t_s + self.cfg.node_merge_s]
        if due:
            self._pending = [m for m in self._pending if m.stamp_s > t_s + self.cfg.node_merge_s]
            for m in sorted(due, key=lambda m: m.stamp_s):
                i = self._attach(m)
                first = min(first, i)
        self._rebuild_from(first)
        self._prune()
        self._check_health()

    def update_tag(self, pose: BundlePose, gimbal_angle_rad: float | None = None) -> bool:
        """Fuse a bundle pose at its capture time ``pose.stamp_s``. gimbal_angle_rad: the gimbal
        reading at capture, used only to initialise (the update itself uses the filter's gimbal
        angle, which ``update_gimbal`` keeps corrected). Returns False if the pose was rejected
        as malformed, too old or too far ahead (an outlier is only known after the gate: see
        ``estimate().counters``)."""
        m = self._tag_measurement(pose, gimbal_angle_rad)
        if m is None:
            self._counts["tag_invalid"] += 1
            return False
        return self._add(m)

    def update_gimbal(self, stamp_s: float, angle_rad: float) -> bool:
        """Fuse the gimbal's angle feedback (rad) stamped stamp_s (s)."""
        stamp_s, angle = _as_float(stamp_s), _as_float(angle_rad)
        if not (math.isfinite(stamp_s) and math.isfinite(angle) and abs(angle) <= math.pi):
            self._counts["gimbal_invalid"] += 1
            return False
        self._gimbal_readings.append((stamp_s, angle))
        return self._add(_Meas("gimbal", stamp_s, (angle,)))

    def update_attitude(self, stamp_s: float, q_W_B: np.ndarray, omega_B: np.ndarray | None = None) -> bool:
        """Fuse the autopilot's attitude q_W_B (4,) wxyz (roll and pitch only: W's yaw says nothing
        about N) and take its body rates omega_B (3,) rad/s in B as the predict's rates from
        stamp_s on (with ``attitude.use_measured_rates``)."""
        stamp_s = _as_float(stamp_s)
        q = _as_vector(q_W_B)
        ok = math.isfinite(stamp_s) and q.shape == (4,) and bool(np.isfinite(q).all())
        n = norm(q) if ok else 0.0
        ok = ok and 0.5 < n < 2.0
        omega = None
        if ok and omega_B is not None:
            w = _as_vector(omega_B)
            if w.shape == (3,) and np.isfinite(w).all() and (np.abs(w) <= self.cfg.attitude.max_rate_rad_s).all():
                omega = w.copy()
            else:
                ok = False
        if not ok:
            self._counts["attitude_invalid"] += 1
            return False
        up_B = quat_to_rot(q / n)[2, :]  # R_W_B^T e_z
        return self._add(_Meas("tilt", stamp_s, (up_B, omega)))

    def estimate(self) -> RelativeEstimate:
        """The estimate at the last predict time (never non-finite)."""
        node = self._nodes[-1] if self._nodes else None
        t_now = node.t if node is not None else math.nan
        since = t_now - self._last_seen_s if math.isfinite(self._last_seen_s) and node is not None else math.inf
        if node is not None and node.s is not None:
            x, P, b = self._output(node)
            status = EstimatorStatus.NOMINAL if since <= self.cfg.dead_reckoning_after_s \
                else EstimatorStatus.DEAD_RECKONING
        elif self._held is not None and self._in_reset:
            x, P, b = self._held
            status = EstimatorStatus.RESET
        else:
            x = np.zeros(NX)
            x[6] = 1.0
            if self._gimbal_readings:
                x[IX_THETA] = self._gimbal_readings[-1][1]
            P, b = self._P0.copy(), np.zeros(3)
            status = EstimatorStatus.RESET if self._in_reset else EstimatorStatus.INITIALISING
        visible = self._last_tag_ok and since <= self.cfg.visible_timeout_s
        return RelativeEstimate(
            stamp_s=float(t_now) if math.isfinite(t_now) else 0.0,
            x=_readonly(x),
            P=_readonly(P),
            accel_bias_N=_readonly(b),
            status=status,
            time_since_seen_s=float(since),
            target_visible=bool(visible),
            counters=EstimatorCounters(**self._counts),
            reset_reason=self._reset_reason,
        )

    # ------------------------------------------------------------------ measurements in

    def _tag_measurement(self, pose: BundlePose, gimbal_angle_rad: float | None) -> _Meas | None:
        try:
            stamp = float(pose.stamp_s)
            R = np.asarray(pose.R_C_N, dtype=float)
            p = np.asarray(pose.p_N_in_C, dtype=float).reshape(-1)
            cov = np.asarray(pose.cov, dtype=float)
            uv = np.asarray(pose.uv_px, dtype=float).reshape(-1)
        except (TypeError, ValueError, AttributeError):
            return None
        if not (math.isfinite(stamp) and R.shape == (3, 3) and p.shape == (3,) and cov.shape == (6, 6)
                and uv.shape == (2,)):
            return None
        if not math.isfinite(float(R.sum() + p.sum() + cov.sum())):
            return None
        if p[2] <= self._depth_min_m or np.max(np.abs(R @ R.T - self._I3)) > 1e-4 or _det3(R) <= 0.0:
            return None
        cov = 0.5 * (cov + cov.T) * self.cfg.tag.cov_scale + self._tag_floor
        if _dpotrf(cov)[1] != 0:  # not positive definite
            return None
        g = None
        if gimbal_angle_rad is not None:
            g = _as_float(gimbal_angle_rad)
            if not (math.isfinite(g) and abs(g) <= math.pi):
                return None
        return _Meas("tag", stamp, (R.copy(), p.copy(), cov, uv.copy() if np.all(np.isfinite(uv)) else None, g))

    def _add(self, m: _Meas) -> bool:
        """Place a valid measurement in the history (or the pending list) and apply it."""
        if not self._nodes:
            return self._queue(m)
        t_last = self._nodes[-1].t
        merge = self.cfg.node_merge_s
        if m.stamp_s < self._nodes[0].t - merge or m.stamp_s < t_last - self.cfg.history_s:
            self._counts["too_old"] += 1
            return False
        if m.stamp_s > t_last + merge:
            if m.stamp_s > t_last + self.cfg.max_future_s:
                self._counts["future"] += 1
                return False
            return self._queue(m)
        i = self._attach(m)
        node = self._nodes[i]
        nodes = self._nodes
        new_rates = m.kind == "tilt" and m.z[1] is not None  # inputs change from node i on
        linear = self.cfg.delayed_update == "linear" and not new_rates
        if node.s is None and linear and i > 0 and nodes[i - 1].s is not None:
            # a node inserted between two estimated ones: link it to both, then as below
            node.s_pri, node.P_pri, node.Phi = self._propagate(nodes[i - 1], node.t)
            node.s, node.P, node.F_upd = node.s_pri.copy(), node.P_pri.copy(), self._I.copy()
            if i + 1 < len(nodes):
                nodes[i + 1].Phi = self._propagate(node, nodes[i + 1].t)[2]
        if node.s is not None:
            # the node's other measurements are applied: fuse this one on top, then carry the
            # change to the later nodes (linearly, or by re-filtering them)
            P_before = node.P
            dx = self._decide(node, m)
            if dx is not None and linear:
                self._correct_forward(i + 1, dx, node.P - P_before)
            elif dx is not None or new_rates:
                self._rebuild_from(i + 1)
        else:
            self._rebuild_from(i)
        self._check_health()
        return True

    def _correct_forward(self, j: int, delta: np.ndarray, dP: np.ndarray) -> None:
        """Carry a change (delta, dP) of node j-1's posterior to nodes j.. through their stored
        Jacobians A = F_upd Phi (the filter's gains held): delta_j = A delta_{j-1},
        dP_j = A dP_{j-1} A^T. Exact for a linear system; the gains of the later nodes' updates are
        not recomputed (their information is kept, slightly mis-weighted)."""
        for node in self._nodes[j:]:
            if node.s is None or node.Phi is None:
                return  # an initial node: its state does not depend on the nodes before it
            A = node.F_upd @ node.Phi
            delta = A @ delta
            dP = A @ dP @ A.T
            node.s = self._boxplus(node.s, delta)
            P = node.P + dP
            node.P = 0.5 * (P + P.T)
            self._counts["replayed_nodes"] += 1

    def _queue(self, m: _Meas) -> bool:
        if len(self._pending) >= 256:
            self._counts["future"] += 1
            return False
        self._pending.append(m)
        return True

    def _flush_pending(self) -> None:
        """After the first node exists: pending measurements older than it are too old."""
        pending, self._pending = self._pending, []
        for m in sorted(pending, key=lambda m: m.stamp_s):
            self._add(m)

    def _attach(self, m: _Meas) -> int:
        """Index of the node m belongs to (created between two nodes if none is within
        node_merge_s); m is appended to its measurements and its rates become the inputs."""
        i = self._node_index(m.stamp_s)
        self._nodes[i].meas.append(m)
        if m.kind == "tilt" and m.z[1] is not None:
            for node in self._nodes[i:]:
                if node.omega_stamp >= m.stamp_s:
                    break
                node.omega, node.omega_stamp = m.z[1], m.stamp_s
        return i

    def _node_index(self, t: float) -> int:
        merge = self.cfg.node_merge_s
        j = bisect.bisect_left(self._times, t)
        best = None
        for k in (j - 1, j):
            if 0 <= k < len(self._times) and abs(self._times[k] - t) <= merge:
                if best is None or abs(self._times[k] - t) < abs(self._times[best] - t):
                    best = k
        if best is not None:
            return best
        prev = self._nodes[j - 1]  # j >= 1: t is inside the history (checked by the callers)
        node = _Node(t, prev.u_cmd, prev.psi, prev.omega, prev.omega_stamp, prev.psi[3:6])
        self._nodes.insert(j, node)
        self._times.insert(j, t)
        return j

    def _append_node(self, t: float, u: np.ndarray, psi: np.ndarray, inherit: _Node | None = None) -> None:
        node = _Node(t, u, psi, omega_N_before=psi[3:6])
        if inherit is not None:
            node.omega, node.omega_stamp = inherit.omega, inherit.omega_stamp
        self._nodes.append(node)
        self._times.append(t)

    def _prune(self) -> None:
        t_min = self._nodes[-1].t - self.cfg.history_s - self.cfg.node_merge_s
        k = 0
        while k < len(self._nodes) - 1 and (self._nodes[k].t < t_min or len(self._nodes) - k > self.cfg.max_nodes):
            k += 1
        if k:
            del self._nodes[:k]
            del self._times[:k]

    def _valid_inputs(self, u_cmd, psi) -> tuple[np.ndarray, np.ndarray]:
        try:
            u = np.array(u_cmd, dtype=float).reshape(-1)
            p = np.array(psi, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            u, p = np.zeros(0), np.zeros(0)
        if u.shape == (NU,) and p.shape == (NP,) and np.isfinite(u).all() and np.isfinite(p).all():
            self._last_u, self._last_psi = u, p
            return u, p
        self._counts["invalid_inputs"] += 1
        return self._last_u.copy(), self._last_psi.copy()

    # ------------------------------------------------------------------ history

    def _rebuild_from(self, j: int) -> None:
        """Recompute nodes j.. (prior from the node before, then their measurements)."""
        for k in range(max(j, 0), len(self._nodes)):
            node = self._nodes[k]
            if node.s is not None:
                self._counts["replayed_nodes"] += 1
            prev = self._nodes[k - 1] if k > 0 else None
            if prev is not None and prev.s is not None:
                node.s_pri, node.P_pri, node.Phi = self._propagate(prev, node.t)
            else:
                node.Phi = None
            if node.s_pri is None:
                for m in node.meas:
                    if m.kind == "tag" and m.accepted is not False and self._init_prior(node, m):
                        break
            if node.s_pri is None:
                node.s = node.P = None
                continue
            node.s, node.P, node.F_upd = node.s_pri.copy(), node.P_pri.copy(), self._I.copy()
            done = [m for m in node.meas if m.accepted or m.fallback]
            if done:
                self._reapply(node, done)
            for m in node.meas:
                if m.accepted is None:
                    self._decide(node, m)

    def _effective_u(self, node: _Node) -> np.ndarray:
        if (self.cfg.attitude.use_measured_rates and node.omega is not None
                and node.t - node.omega_stamp <= self.cfg.attitude.rates_max_age_s):
            u = node.u_cmd.copy()
            u[1:4] = node.omega
            return u
        return node.u_cmd

    def _propagate(self, a: _Node, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(prior s, P, Phi) at t from node a's posterior: the model's RK4 in steps <= max_step_s;
        P through Phi and Qd of ``ErrorStateModel.step`` (the model's Jacobians and input noise);
        Phi (ne, ne): d prior / d posterior of a over the whole interval."""
        s, P = a.s.copy(), a.P
        dt = t - a.t
        Phi_all = self._I.copy()
        if dt <= 0.0:
            return s, P.copy(), Phi_all
        u = self._effective_u(a)
        psi = a.psi
        if self.cfg.frame_angular_acceleration and a.omega_N_before is not None:
            d_omega = psi[3:6] - a.omega_N_before
            if np.any(d_omega):
                s[IX_V], J = euler_velocity_jump(s[IX_P], s[IX_V], d_omega)
                P = P.copy()
                P[IE_V, :] += J @ P[IE_P, :]
                P[:, IE_V] += P[:, IE_P] @ J.T
                Phi_all[IE_V, IE_P] = J
        n = max(1, int(math.ceil(dt / self.cfg.max_step_s - 1e-9)))
        h = dt / n
        for _ in range(n):
            x_next, Phi, Qd = self.model.step(s, u, psi, h)
            P = Phi @ P @ Phi.T + Qd
            Phi_all = Phi @ Phi_all
            s[:NX] = x_next
        return s, 0.5 * (P + P.T), Phi_all

    def _init_prior(self, node: _Node, m: _Meas) -> bool:
        """Prior of node from a tag pose (and the gimbal angle at its capture): pose inverted
        through the gimbal, velocity zero with the ``init`` covariance."""
        R_C_N, p_C, _, _, g = m.z
        if g is None:
            near = [(abs(ts - m.stamp_s), a) for (ts, a) in self._gimbal_readings]
            if not near or min(near)[0] > self.cfg.init.gimbal_max_age_s:
                return False
            g = min(near)[1]  # the reading closest to the capture time
        R_C_B = np_R_C_B(g)
        s = np.zeros(NX + self.nb)
        s[IX_P] = -R_C_N.T @ (p_C + R_C_B @ self._p_C_in_B)  # inverse of target_in_camera
        s[IX_Q] = rot_to_quat(R_C_N.T @ R_C_B)
        s[IX_THETA] = g
        node.s_pri, node.P_pri = s, self._P0.copy()
        return True

    # ------------------------------------------------------------------ the update

    def _residual(self, x: np.ndarray, m: _Meas, uv: bool = False):
        """(r, H, R) of measurement m at state x; for a tag, uv selects its bearing-only form."""
        if m.kind == "gimbal":
            return np.array([m.z[0] - x[IX_THETA]]), self._H_gimbal, self._R_gimbal
        if m.kind == "tilt":
            up_hat, H = self.model.tilt(x)
            return m.z[0] - up_hat, H, self._R_tilt
        R_meas, p_meas, cov, uv_meas, _ = m.z
        if uv:
            uv_hat, H = self.model.image(x)
            return uv_meas - uv_hat, H, self._R_uv
        R_hat, p_hat, H = self.model.tag(x)
        return np.concatenate([so3_log(R_meas @ R_hat.T), p_meas - p_hat]), H, cov

    def _decide(self, node: _Node, m: _Meas) -> np.ndarray | None:
        """Gate m at node's posterior so far; fuse it if it passes; count the outcome. Returns
        the error-state correction applied (None if rejected)."""
        x = node.s
        kind = m.kind
        if kind != "tag":
            r, H, R = self._residual(x, m)
            gate = self.cfg.gimbal.gate_chi2 if kind == "gimbal" else self.cfg.attitude.gate_chi2
            dx = self._kalman(node, r, H, R, gate)
            m.accepted = dx is not None
            name = "gimbal" if kind == "gimbal" else "attitude"
            self._counts[f"{name}_accepted" if m.accepted else f"{name}_gated"] += 1
            if kind == "gimbal":
                self._consecutive_gimbal_gated = 0 if m.accepted else self._consecutive_gimbal_gated + 1
            return dx
        dx = self._kalman(node, *self._residual(x, m), self.cfg.tag.gate_chi2)
        m.accepted = dx is not None
        if m.accepted:
            self._counts["tag_accepted"] += 1
            self._tag_seen(m, True)
            return dx
        self._counts["tag_gated"] += 1
        if (self.cfg.tag.uv_fallback and m.z[3] is not None
                and target_in_camera_np(x[:NX], self.params)[2] > self._depth_min_m):
            dx = self._kalman(node, *self._residual(x, m, uv=True), self.cfg.tag.uv_gate_chi2)
            m.fallback = dx is not None
            if m.fallback:
                self._counts["uv_fallback"] += 1
        self._tag_seen(m, m.fallback, pose_ok=False)
        return dx

    def _reapply(self, node: _Node, ms: list) -> None:
        """Fuse the already-accepted measurements ms of node (no gate) in one stacked update
        (equal to fusing them one after the other, up to the relinearization between them)."""
        parts = [self._residual(node.s, m, uv=not m.accepted) for m in ms]
        if len(parts) == 1:
            self._kalman(node, *parts[0], None)
            return
        key = len(ms)
        if node.R_stack is None or node.R_stack[0] != key:  # block-diagonal R, cached per node
            n = sum(p[0].size for p in parts)
            R = np.zeros((n, n))
            o = 0
            for p in parts:
                k = p[0].size
                R[o:o + k, o:o + k] = p[2]
                o += k
            node.R_stack = (key, R)
        self._kalman(node, np.concatenate([p[0] for p in parts]), np.vstack([p[1] for p in parts]),
                     node.R_stack[1], None)

    def _tag_seen(self, m: _Meas, ok: bool, pose_ok: bool = True) -> None:
        """ok: the pose or its bearing was fused; pose_ok: the pose itself was."""
        self._last_tag_ok = ok
        self._consecutive_pose_gated = 0 if pose_ok else self._consecutive_pose_gated + 1
        if ok:
            self._consecutive_gated = 0
            self._last_seen_s = max(self._last_seen_s, m.stamp_s)
        else:
            self._consecutive_gated += 1

    def _kalman(self, node: _Node, r: np.ndarray, H: np.ndarray, R: np.ndarray,
                gate: float | None) -> np.ndarray | None:
        """Mahalanobis gate (if gate) and update of node's posterior; returns the correction
        dx (ne,) applied, or None if rejected. P+ = P - P H^T S^-1 H P (symmetrized; the gain is
        optimal, so this equals Joseph's form); S by Cholesky (LAPACK dposv): a non-positive-
        definite S rejects the update. node.F_upd <- (I - K H) F_upd."""
        P = node.P
        PHt = P @ H.T
        S = H @ PHt + R
        _, L, info = _dposv(S, np.column_stack([PHt.T, r]))  # [S^-1 H P | S^-1 r] = [K^T | S^-1 r]
        if info != 0:
            return None
        Sinv_r = L[:, -1]
        nis = float(r @ Sinv_r)
        if not math.isfinite(nis) or (gate is not None and nis > gate):
            return None
        Kt = L[:, :-1]
        P = P - PHt @ Kt
        node.P = 0.5 * (P + P.T)
        dx = PHt @ Sinv_r
        node.s = self._boxplus(node.s, dx)
        node.F_upd = node.F_upd - Kt.T @ (H @ node.F_upd)
        return dx

    def _boxplus(self, s: np.ndarray, d: np.ndarray) -> np.ndarray:
        """s [+] d: p, v, theta, b added; q_N_B <- Exp(dphi) (x) q_N_B (left, N-frame), in scalar
        arithmetic (a third of the numpy version's cost)."""
        out = s.copy()
        out[0:6] += d[0:6]
        out[IX_THETA] += d[IE_THETA]
        if self.nb:
            out[NX:] += d[NE_BASE:]
        wx, wy, wz = float(d[6]), float(d[7]), float(d[8])
        a = math.sqrt(wx * wx + wy * wy + wz * wz)
        c, k = (1.0, 0.5) if a < 1e-9 else (math.cos(0.5 * a), math.sin(0.5 * a) / a)
        ax, ay, az = k * wx, k * wy, k * wz
        qw, qx, qy, qz = float(s[6]), float(s[7]), float(s[8]), float(s[9])
        w = c * qw - ax * qx - ay * qy - az * qz
        x = c * qx + ax * qw + ay * qz - az * qy
        y = c * qy - ax * qz + ay * qw + az * qx
        z = c * qz + ax * qy - ay * qx + az * qw
        n = math.sqrt(w * w + x * x + y * y + z * z)
        out[6], out[7], out[8], out[9] = w / n, x / n, y / n, z / n
        return out

    # ------------------------------------------------------------------ health

    def _check_health(self) -> None:
        """Reset the filter if the newest node diverged (non-finite, sigma bounds, gating)."""
        node = self._nodes[-1] if self._nodes else None
        if node is None or node.s is None:
            return
        P = node.P
        if not (math.isfinite(float(node.s.sum())) and math.isfinite(float(P.sum()))):
            self._diverge("non-finite state or covariance")
            return
        dv = self.cfg.divergence
        var_p = max(P[0, 0], P[1, 1], P[2, 2])
        var_phi = max(P[6, 6], P[7, 7], P[8, 8])
        if var_p > dv.max_position_sigma_m ** 2:
            self._diverge(f"position sigma {math.sqrt(var_p):.2f} m above {dv.max_position_sigma_m} m")
        elif var_phi > dv.max_attitude_sigma_rad ** 2:
            self._diverge(f"attitude sigma {math.degrees(math.sqrt(var_phi)):.1f} deg above "
                          f"{dv.max_attitude_sigma_deg} deg")
        elif self._consecutive_gated >= dv.max_consecutive_gated:
            self._diverge(f"{self._consecutive_gated} tag poses gated in a row")
        elif self._consecutive_pose_gated >= dv.max_consecutive_pose_gated:
            # bearings that fit while every pose is rejected: a wrong but self-consistent state
            # (e.g. initialised from a flipped pose), which the bearing alone can keep alive
            self._diverge(f"{self._consecutive_pose_gated} tag poses gated in a row (their bearings fused)")
        elif self._consecutive_gimbal_gated >= dv.max_consecutive_gimbal_gated:
            # the encoder measures theta directly: if it never fits, the state's theta is wrong
            self._diverge(f"{self._consecutive_gimbal_gated} gimbal readings gated in a row")
        else:
            self._in_reset = False

    def _output(self, node: _Node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x with (u_I, v_I) the projection of the pose, P, b) of a healthy node; kept as the
        estimate held through a reset."""
        x = node.s[:NX].copy()
        p_C = target_in_camera_np(x, self.params)
        if p_C[2] > self._depth_min_m:
            uv = np.array(project_point(p_C, self.params.fx_px, self.params.fy_px))
            if np.isfinite(uv).all():
                self._last_uv = uv
        x[IX_UI], x[IX_VI] = self._last_uv
        b = node.s[NX:].copy() if self.nb else np.zeros(3)
        self._held = (x, node.P.copy(), b)
        return self._held

    def _diverge(self, reason: str) -> None:
        """Reset: every node keeps its inputs and loses its state and measurements; the next
        valid tag pose re-initialises."""
        self._counts["resets"] += 1
        self._reset_reason = reason
        self._in_reset = True
        self._consecutive_gated = self._consecutive_pose_gated = self._consecutive_gimbal_gated = 0
        self._last_tag_ok = False
        self._pending = []
        for node in self._nodes:
            node.meas = []
            node.s = node.P = node.s_pri = node.P_pri = None


def _as_float(v) -> float:
    """float(v), or NaN for anything that is not a number."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _as_vector(v) -> np.ndarray:
    """A flat float array of v, or an empty one for anything that is not numeric."""
    try:
        return np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return np.zeros(0)


def _det3(R: np.ndarray) -> float:
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a

