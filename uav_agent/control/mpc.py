"""SQP real-time-iteration MPC on OSQP for the active-perception model (COPA and its baselines).

One QP per call, full-space (states and controls are variables):

    z = [X_0 .. X_H (13 each), U_0 .. U_{H-1} (5 each), S_1 .. S_H (n_soft each)]

    min  sum_k |X_k - xref_k|_Q^2 + |U_k - uref|_R^2 + |X_H - xref_H|_Qf^2 + sum l1*S + quad*S^2
    s.t. X_0 = x0
         X_{k+1} = A_k X_k + B_k U_k + c_k          (RK4 linearized at the shifted plan)
         T_min <= T_k <= T_max, |Omega_k| <= Omega_max, |theta_dot_k| <= theta_dot_max  (hard)
         theta_min <= theta_k <= theta_max                                                (hard)
         |u_I,k| <= u_max + s, |v_I,k| <= v_max + s                                      (soft)
         Jz_k X_k + d_k >= z_min - s          (depth ^C p_N,z linearized)                 (soft)
         |q_x,k|, |q_y,k| <= sin(atan(a_max/g)/2) + s   (tilt envelope, N is level)       (soft)
         S >= 0

The Hessian (Gauss-Newton = the cost's own, diagonal) and the CSC patterns of P and A are fixed
at construction; each call writes only value arrays (``Ax``, ``l``, ``u``, ``q``) through index
maps built once, and warm-starts OSQP with the previous primal/dual solution shifted by the
elapsed time (fractional stages, linear interpolation). The QP is scaled once at start-up
(image states in focal-length units, then Ruiz equilibration of a nominal linearization) and OSQP
runs with scaling=0: OSQP's own scaling is recomputed on every matrix update and cost ~2/3 of it.
Planned inputs are clipped into their (hard) box to remove ADMM's eps-level violations.
A cold start (first call, after reset or hover fallback) rolls hover out through the model and
runs ``init_iterations`` SQP iterations (loose tolerances first).

Robustness on the real plant: x0's quaternion is put in the warm start's hemisphere (q and -q
are one attitude, the linearization is not sign-invariant; a measured relative yaw near 180 deg
flips sign with noise and used to stall OSQP for tens of steps and end in a crash); the hover
fallback levels the UAV (zero body rates would hold the tilt it had when the QP failed). The tilt
rows are optional (``tilt_constraint``, off in the shipped configs: see configs/mpc/copa.yaml).

Quaternions are wxyz (``common.model``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import osqp
from osqp.interface import SolverStatus
import scipy.sparse as sp

from common.config import GRAVITY_MPS2, VehicleConfig
from common.mathutil import clamp
from common.model import (
    IX_Q, IX_THETA, IX_UI, IX_VI, NU, NX, ActivePerceptionModel, ModelParams, consistent_image_state,
)
from uav_agent.control.codegen import NW_STAGE, Linearization, get_linearization
from uav_agent.control.config import MPCConfig

STATUS_OK = "ok"
STATUS_FALLBACK_SHIFT = "fallback_shift"
STATUS_FALLBACK_HOVER = "fallback_hover"

_OSQP_SOLVED = int(SolverStatus.OSQP_SOLVED)
_OSQP_SOLVED_INACCURATE = int(SolverStatus.OSQP_SOLVED_INACCURATE)
_OSQP_MAX_ITER = int(SolverStatus.OSQP_MAX_ITER_REACHED)

IX_QX, IX_QY = IX_Q.start + 1, IX_Q.start + 2


def align_quaternion_reference(x_ref: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """x_ref (H+1, 13) with each reference quaternion in the hemisphere of its predecessor,
    starting from q0 (wxyz): the quadratic cost on (q - q_ref) is then a yaw/tilt error, not the
    distance between q and -q."""
    out = np.array(x_ref, dtype=float)
    q = out[:, IX_Q]
    # sign of each quaternion relative to its (raw) predecessor, chained from q0
    dots = np.einsum("ij,ij->i", q, np.vstack([np.asarray(q0, dtype=float)[None, :], q[:-1]]))
    signs = np.cumprod(np.where(dots < 0.0, -1.0, 1.0))
    out[:, IX_Q] = q * signs[:, None]
    return out


@dataclass
class MPCSolution:
    """Result of one MPC call.

    x: (H+1, 13) planned states; u: (H, 5) planned controls; status: 'ok' | 'fallback_shift' |
    'fallback_hover'; osqp_status: OSQP's status string; iterations: OSQP iterations (0 if no QP
    ran); slack_max: largest soft-constraint slack (units of each constraint); timing_ms:
    {'linearize', 'qp', 'extract', 'total'} in ms.
    """

    x: np.ndarray
    u: np.ndarray
    status: str
    osqp_status: str
    iterations: int
    slack_max: float
    timing_ms: dict = field(default_factory=dict)
    slacks: np.ndarray | None = None

    @property
    def u0(self) -> np.ndarray:
        return self.u[0]


@dataclass(frozen=True)
class Bounds:
    thrust_min: float
    thrust_max: float
    rate_max: float
    theta_min: float
    theta_max: float
    theta_dot_max: float
    u_max: float
    v_max: float
    z_min: float
    tilt_q_max: float


def mpc_bounds(cfg: MPCConfig, vehicle: VehicleConfig) -> Bounds:
    g = GRAVITY_MPS2
    quad = vehicle.quadrotor
    t_min = cfg.thrust_min_mps2 if cfg.thrust_min_mps2 is not None else g - quad.accel_max_m_s2
    t_max = (cfg.thrust_max_mps2 if cfg.thrust_max_mps2 is not None
             else min(g + quad.accel_max_m_s2, quad.thrust_max_mps2))
    if not 0.0 < t_min < g < t_max:
        raise ValueError(f"thrust bounds [{t_min}, {t_max}] m/s^2 must bracket hover {g}")
    gim = vehicle.gimbal
    if cfg.gimbal == "fixed":
        th = math.radians(cfg.fixed_gimbal_angle_deg)
        th_min, th_max = th, th
    else:
        th_min, th_max = gim.angle_min, gim.angle_max
    tilt = math.atan(quad.accel_max_m_s2 / g)
    return Bounds(
        thrust_min=t_min, thrust_max=t_max, rate_max=quad.body_rate_max_rad_s,
        theta_min=th_min, theta_max=th_max,
        theta_dot_max=gim.rate_max if cfg.gimbal == "mpc" else 0.0,
        u_max=vehicle.camera.u_max_px, v_max=vehicle.camera.v_max_px, z_min=vehicle.camera.z_min_m,
        tilt_q_max=math.sin(tilt / 2.0),
    )


class _Blocks:
    """Stage-indexed blocks of a vector: (start, n_stages, width). Builds shift index maps."""

    def __init__(self):
        self.blocks: list[tuple[int, int, int]] = []
        self.special: list[tuple[int, int, object]] = []  # (start, width, fn(j) -> idx array)
        self.size = 0

    def add(self, n_stages: int, width: int) -> int:
        start = self.size
        if n_stages * width:
            self.blocks.append((start, n_stages, width))
        self.size += n_stages * width
        return start

    def add_special(self, width: int, fn) -> int:
        start = self.size
        self.special.append((start, width, fn))
        self.size += width
        return start

    def shift_index(self, j: int) -> np.ndarray:
        idx = np.arange(self.size)
        for start, n, w in self.blocks:
            k = np.minimum(np.arange(n) + j, n - 1)
            idx[start:start + n * w] = (start + k[:, None] * w + np.arange(w)[None, :]).ravel()
        for start, w, fn in self.special:
            idx[start:start + w] = fn(j)
        return idx


class MPCSolver:
    """SQP-RTI MPC: ``solve(x0, x_ref, psi)`` -> :class:`MPCSolution`.

    cfg: the method's :class:`MPCConfig`; vehicle: :class:`VehicleConfig`. The image states are
    decoupled (held constant, unweighted) when neither the image cost nor the FOV constraint uses
    them, so a body-fixed camera looking away cannot make the QP ill-conditioned.
    """

    def __init__(self, cfg: MPCConfig, vehicle: VehicleConfig, linearization: Linearization | None = None):
        self.cfg = cfg
        self.vehicle = vehicle
        self.H = H = cfg.horizon
        self.dt = cfg.dt_s
        self.params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
        self.bounds = mpc_bounds(cfg, vehicle)
        self.uses_image_states = cfg.image_cost or cfg.fov_constraint
        self.lin = linearization if linearization is not None else get_linearization(
            self.params, self.dt, H, codegen=cfg.codegen)
        if self.lin.horizon != H:
            raise ValueError("linearization horizon does not match the config")
        if cfg.codegen and not self.lin.compiled:
            warnings.warn("MPC runs without compiled linearization", RuntimeWarning)
        self.u_hover = np.array([GRAVITY_MPS2, 0.0, 0.0, 0.0, 0.0])
        self._F = ActivePerceptionModel(self.params, self.dt).F  # cold-start rollout only
        self._build_qp()
        self.reset()

    # ------------------------------------------------------------------ construction

    def _build_qp(self) -> None:
        cfg, H, b, L = self.cfg, self.H, self.bounds, self.lin.layout
        soft: list[tuple[str, int | None, float]] = []  # (kind, state index or None for depth, bound)
        if cfg.fov_constraint:
            soft += [("u", IX_UI, b.u_max), ("v", IX_VI, b.v_max)]
        if cfg.depth_constraint:
            soft += [("depth", None, b.z_min)]
        if cfg.tilt_constraint:
            soft += [("qx", IX_QX, b.tilt_q_max), ("qy", IX_QY, b.tilt_q_max)]
        self.soft_kinds = [s[0] for s in soft]
        ns = self.ns = len(soft)

        # ---- variables
        zb = _Blocks()
        oX = zb.add(H + 1, NX)
        oU = zb.add(H, NU)
        oS = zb.add(H, ns)
        self.nz = n = zb.size
        self.oX, self.oU, self.oS = oX, oU, oS

        # ---- rows
        rb = _Blocks()
        r_dyn_holder: list[int] = []
        r_x0 = rb.add_special(NX, lambda j: (np.arange(NX) if j == 0
                                             else r_dyn_holder[0] + NX * min(j - 1, H - 1) + np.arange(NX)))
        r_dyn = rb.add(H, NX)
        r_dyn_holder.append(r_dyn)
        r_u = rb.add(H, NU)
        r_th = rb.add(H, 1)
        rows_per_stage = sum(1 if k == "depth" else 2 for k in self.soft_kinds)
        r_soft = rb.add(H, rows_per_stage)
        r_sl = rb.add(H, ns)
        self.m = m = rb.size
        self.r_x0, self.r_dyn, self.r_u, self.r_th, self.r_soft, self.r_sl = r_x0, r_dyn, r_u, r_th, r_soft, r_sl

        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        tags: list[np.ndarray] = []  # 0 constant, 1 A, 2 B, 3 J (entry order = source order)
        K = np.arange(H)

        def put(r, c, v, tag=0):
            r = np.asarray(r).ravel(); c = np.asarray(c).ravel()
            rows.append(r); cols.append(c)
            vals.append(np.broadcast_to(np.asarray(v, float), r.shape).copy())
            tags.append(np.full(r.shape, tag))

        # x0
        put(r_x0 + np.arange(NX), oX + np.arange(NX), 1.0)
        # dynamics: X_{k+1} - A_k X_k - B_k U_k = c_k
        put(r_dyn + NX * K[:, None] + np.arange(NX)[None, :], oX + NX * (K[:, None] + 1) + np.arange(NX)[None, :], 1.0)
        put(r_dyn + NX * K[:, None] + L.A_rows[None, :], oX + NX * K[:, None] + L.A_cols[None, :], 0.0, 1)
        put(r_dyn + NX * K[:, None] + L.B_rows[None, :], oU + NU * K[:, None] + L.B_cols[None, :], 0.0, 2)
        # input box
        put(r_u + np.arange(NU * H), oU + np.arange(NU * H), 1.0)
        # theta of X_1..X_H
        put(r_th + K, oX + NX * (K + 1) + IX_THETA, 1.0)
        # soft constraints, stage-major
        l_soft = np.zeros((H, rows_per_stage))
        u_soft = np.zeros((H, rows_per_stage))
        self._depth_row = None
        rr = 0
        for j, (kind, ix, bound) in enumerate(soft):
            s_col = oS + ns * K + j
            r = r_soft + rows_per_stage * K + rr
            if kind == "depth":
                put(r[:, None] + 0 * L.J_cols[None, :], oX + NX * (K[:, None] + 1) + L.J_cols[None, :], 0.0, 3)
                put(r, s_col, 1.0)
                l_soft[:, rr] = bound  # minus d_k, per step
                u_soft[:, rr] = np.inf
                self._depth_row = rr
                rr += 1
            else:
                x_col = oX + NX * (K + 1) + ix
                put(r, x_col, 1.0); put(r, s_col, -1.0)              # x - s <= bound
                put(r + 1, x_col, 1.0); put(r + 1, s_col, 1.0)       # x + s >= -bound
                l_soft[:, rr], u_soft[:, rr] = -np.inf, bound
                l_soft[:, rr + 1], u_soft[:, rr + 1] = -bound, np.inf
                rr += 2
        # slacks >= 0
        put(r_sl + np.arange(ns * H), oS + np.arange(ns * H), 1.0)

        rows_a = np.concatenate(rows); cols_a = np.concatenate(cols)
        vals_a = np.concatenate(vals); tags_a = np.concatenate(tags)
        nnz = rows_a.size
        ids = np.arange(1, nnz + 1, dtype=float)
        Aid = sp.coo_matrix((ids, (rows_a, cols_a)), shape=(m, n)).tocsc()
        Aid.sort_indices()
        if Aid.nnz != nnz:
            raise AssertionError("duplicate entries in the QP constraint pattern")
        pos = np.empty(nnz, dtype=np.int64)
        pos[Aid.data.astype(np.int64) - 1] = np.arange(nnz)
        self._A_indices = Aid.indices.copy()
        self._A_indptr = Aid.indptr.copy()
        self._Ax = np.zeros(nnz)
        self._Ax[pos] = vals_a
        self._dest_A = pos[tags_a == 1].reshape(H, -1)
        self._dest_B = pos[tags_a == 2].reshape(H, -1)
        self._dest_J = pos[tags_a == 3].reshape(H, -1)

        # ---- bounds
        self._l = np.zeros(m)
        self._u = np.zeros(m)
        ulo = np.array([b.thrust_min, -b.rate_max, -b.rate_max, -b.rate_max, -b.theta_dot_max])
        uhi = np.array([b.thrust_max, b.rate_max, b.rate_max, b.rate_max, b.theta_dot_max])
        self._u_lo, self._u_hi = ulo, uhi
        self._l[r_u:r_u + NU * H] = np.tile(ulo, H)
        self._u[r_u:r_u + NU * H] = np.tile(uhi, H)
        self._l[r_th:r_th + H] = b.theta_min
        self._u[r_th:r_th + H] = b.theta_max
        self._l[r_soft:r_soft + H * rows_per_stage] = l_soft.ravel()
        self._u[r_soft:r_soft + H * rows_per_stage] = u_soft.ravel()
        self._l[r_sl:r_sl + ns * H] = 0.0
        self._u[r_sl:r_sl + ns * H] = np.inf
        self._rows_per_stage = rows_per_stage
        self._depth_lb_base = b.z_min

        # ---- cost
        self._set_cost_arrays()
        self._uref = np.tile(self.u_hover, H)

        # decoupling of the image states (rows IX_UI, IX_VI of A, B, c)
        if not self.uses_image_states:
            a_img = np.isin(L.A_rows, (IX_UI, IX_VI))
            a_diag = a_img & (L.A_rows == L.A_cols)
            self._A_img_mask = a_img
            self._A_img_vals = np.where(a_diag, 1.0, 0.0)[a_img]
            self._B_img_mask = np.isin(L.B_rows, (IX_UI, IX_VI))

        # ---- shift maps
        self._zblocks, self._rblocks = zb, rb
        self._shift_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}

        # ---- fixed scaling (computed once, OSQP runs with scaling=0): z = D z_s, rows times E,
        # cost times c. OSQP's own Ruiz scaling is re-run on every matrix update (~2/3 of the
        # update cost here); a fixed equilibration of a nominal linearization does as well.
        self._col_of_entry = np.repeat(np.arange(n), np.diff(self._A_indptr))
        self._compute_scaling(self.cfg.osqp.scaling)
        DE = self._D[self._col_of_entry] * self._E[self._A_indices]
        self._DE_entry = DE
        self._Axs = self._Ax * DE
        self._fac_A = -DE[self._dest_A]
        self._fac_B = -DE[self._dest_B]
        self._fac_J = DE[self._dest_J]
        if not self.uses_image_states:
            dA = self._dest_A[:, self._A_img_mask]
            self._dest_A_img = dA
            self._A_img_vals_s = -np.broadcast_to(self._A_img_vals, dA.shape) * DE[dA]
            self._dest_B_img = self._dest_B[:, self._B_img_mask]
        inf = osqp.OSQP().constant("OSQP_INFTY")
        self._inf = inf
        E = self._E
        self._l_step = np.where(np.isfinite(self._l), self._l * E, -inf)
        self._u_step = np.where(np.isfinite(self._u), self._u * E, inf)
        self._depth_rows = (self.r_soft + rows_per_stage * np.arange(H) + self._depth_row
                            if self._depth_row is not None else np.zeros(0, dtype=np.int64))
        self._E_x0 = E[r_x0:r_x0 + NX]
        self._E_dyn = E[r_dyn:r_dyn + NX * H]
        self._E_depth = E[self._depth_rows]
        self._y_to_s = self._c / E  # y_s = y * c / E
        self._set_q_scaled()
        self._P_csc = self._P_matrix()
        self._setup_osqp()

    def _set_cost_arrays(self) -> None:
        cfg, H = self.cfg, self.H
        Q = np.zeros(NX)
        Q[0:3] = cfg.Q.position
        Q[3:6] = cfg.Q.velocity
        Q[IX_QX] = Q[IX_QY] = cfg.Q.tilt
        Q[IX_Q.start] = Q[IX_Q.start + 3] = cfg.Q.yaw
        if cfg.image_cost:
            Q[IX_UI], Q[IX_VI] = cfg.Q.image
        Q[IX_THETA] = cfg.Q.gimbal_angle if cfg.gimbal == "mpc" else 0.0
        R = np.array([cfg.R.thrust, *cfg.R.body_rate, cfg.R.gimbal_rate if cfg.gimbal == "mpc" else 0.0])
        s_l1, s_q = [], []
        sw = cfg.soft
        for kind in self.soft_kinds:
            if kind in ("u", "v"):
                s_l1.append(sw.fov_l1); s_q.append(sw.fov_quad)
            elif kind == "depth":
                s_l1.append(sw.depth_l1); s_q.append(sw.depth_quad)
            else:
                s_l1.append(sw.tilt_l1); s_q.append(sw.tilt_quad)
        self._Qd = Q
        self._Rd = R
        self._Qdiag_all = np.concatenate([np.tile(Q, H), cfg.terminal_scale * Q]).reshape(H + 1, NX)
        self._slack_l1 = np.array(s_l1)
        self._slack_q = np.array(s_q)

    def _set_q_scaled(self) -> None:
        H, cD = self.H, self._c * self._D
        self._q_x_fac = -2.0 * self._Qdiag_all.ravel() * cD[self.oX:self.oU]
        self._qs = np.zeros(self.nz)
        self._qs[self.oU:self.oS] = -2.0 * np.tile(self._Rd, H) * self._uref * cD[self.oU:self.oS]
        self._qs[self.oS:] = np.tile(self._slack_l1, H) * cD[self.oS:]

    def _nominal_values(self) -> np.ndarray:
        """Constraint values of a representative linearization (hover 2 m above and 1 m beside
        the target, camera pitched towards it), used only to compute the fixed scaling."""
        H, L = self.H, self.lin.layout
        x = np.zeros(NX)
        x[0:3] = [-1.0, 0.5, 2.0]
        x[IX_Q.start] = 1.0
        x[IX_THETA] = 0.0 if self.bounds.theta_max == self.bounds.theta_min else 0.4
        x = consistent_image_state(x, self.params)
        w = self.lin.inputs()
        w[:, :NX] = x
        w[:, NX:NX + NU] = self.u_hover
        w[:, NX + NU:NX + NU + 6] = 0.0
        w[:, NX + NU + 6:NW_STAGE] = x
        out = self.lin.evaluate()
        Ax = self._Ax.copy()
        Ax[self._dest_A] = -out[:, L.o_A]
        Ax[self._dest_B] = -out[:, L.o_B]
        if self._dest_J.size:
            Ax[self._dest_J] = out[:, L.o_J]
        return Ax

    def _compute_scaling(self, iterations: int = 15) -> None:
        """Ruiz equilibration of the KKT matrix [P A'; A 0] (as OSQP does) on a nominal
        linearization, starting from the image states in focal-length units, plus cost scaling."""
        n, m = self.nz, self.m
        D = np.ones(n)
        for k in range(self.H + 1):
            D[self.oX + NX * k + IX_UI] = self.params.fx_px
            D[self.oX + NX * k + IX_VI] = self.params.fy_px
        E = np.ones(m)
        c = 1.0
        Ax = np.abs(self._nominal_values())
        Pd = np.abs(2.0 * np.concatenate([self._Qdiag_all.ravel(), np.tile(self._Rd, self.H),
                                          np.tile(self._slack_q, self.H)]))
        rows, cols = self._A_indices, self._col_of_entry
        for _ in range(iterations):
            As = Ax * D[cols] * E[rows]
            col_norm = np.maximum(c * Pd * D * D, 0.0)
            np.maximum.at(col_norm, cols, As)
            row_norm = np.zeros(m)
            np.maximum.at(row_norm, rows, As)
            col_norm = np.where(col_norm < 1e-4, 1.0, col_norm)
            row_norm = np.where(row_norm < 1e-4, 1.0, row_norm)
            D = D * np.clip(1.0 / np.sqrt(col_norm), 1e-4, 1e4)
            E = E * np.clip(1.0 / np.sqrt(row_norm), 1e-4, 1e4)
            # cost scaling as OSQP: 1 / max(mean column norm of P, |q|_inf) at a typical q
            p_cols = c * Pd * D * D
            mean_p = float(np.mean(p_cols)) if p_cols.size else 1.0
            q_typ = np.abs(2.0 * np.concatenate([self._Qdiag_all.ravel() * 2.0, np.tile(self._Rd * self.u_hover, self.H),
                                                 np.tile(self._slack_l1, self.H)])) * D * c
            gamma = max(mean_p, float(q_typ.max()), 1e-4)
            c = c * clamp(float(1.0 / gamma), 1e-4, 1e4)
        self._D, self._E, self._c = D, E, c

    def _P_diag(self) -> np.ndarray:
        # OSQP's cost is 1/2 z'Pz + q'z: P = 2 diag(weights)
        return 2.0 * np.concatenate([self._Qdiag_all.ravel(), np.tile(self._Rd, self.H),
                                     np.tile(self._slack_q, self.H)]) * self._c * self._D ** 2

    def _P_matrix(self) -> sp.csc_matrix:
        n = self.nz
        return sp.csc_matrix((self._P_diag(), np.arange(n), np.arange(n + 1)), shape=(n, n))

    def _setup_osqp(self) -> None:
        s = self.cfg.osqp
        self._osqp = osqp.OSQP()
        settings = dict(
            eps_abs=s.eps_abs, eps_rel=s.eps_rel, eps_prim_inf=s.eps_prim_inf, eps_dual_inf=s.eps_dual_inf,
            max_iter=s.max_iter, check_termination=s.check_termination, warm_starting=s.warm_starting,
            polishing=s.polishing, adaptive_rho=s.adaptive_rho, adaptive_rho_interval=s.adaptive_rho_interval,
            rho=s.rho, sigma=s.sigma, alpha=s.alpha, verbose=s.verbose,
        )
        # placeholder values for the varying entries (pattern only matters)
        Ax0 = self._Axs.copy()
        Ax0[self._dest_A] = 1.0
        Ax0[self._dest_B] = 1.0
        Ax0[self._dest_J] = 1.0
        A0 = sp.csc_matrix((Ax0, self._A_indices, self._A_indptr), shape=(self.m, self.nz))
        settings["scaling"] = 0  # our fixed scaling instead, see _compute_scaling
        self._osqp.setup(self._P_csc, self._qs.copy(), A0, self._l_step.copy(), self._u_step.copy(), **settings)
        self._osqp_inf = self._osqp.constant("OSQP_INFTY")
        self._solver = self._osqp._solver  # direct handle: skips the wrapper's per-call dict building

    # ------------------------------------------------------------------ public

    @property
    def P_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        return self._P_csc.indices.copy(), self._P_csc.indptr.copy()

    @property
    def A_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        return self._A_indices.copy(), self._A_indptr.copy()

    def reset(self) -> None:
        """Forget the previous solution (next call is a cold start)."""
        self._z_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
        self._n_fail = 0

    def set_weights(self, cfg: MPCConfig) -> None:
        """Change the cost weights (same flags and horizon): updates P's values and q's L1 part."""
        if (cfg.horizon, cfg.gimbal, cfg.image_cost, cfg.fov_constraint, cfg.depth_constraint,
                cfg.tilt_constraint) != (self.cfg.horizon, self.cfg.gimbal, self.cfg.image_cost,
                                         self.cfg.fov_constraint, self.cfg.depth_constraint,
                                         self.cfg.tilt_constraint):
            raise ValueError("set_weights cannot change the QP structure; build a new MPCSolver")
        self.cfg = cfg
        self._set_cost_arrays()
        self._P_csc.data[:] = self._P_diag()
        self._set_q_scaled()
        self._osqp.update(Px=self._P_csc.data.copy())

    def _shift_maps(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        maps = self._shift_cache.get(j)
        if maps is None:
            maps = (self._zblocks.shift_index(j), self._rblocks.shift_index(j))
            self._shift_cache[j] = maps
        return maps

    def _shifted(self, v: np.ndarray, which: int, shift_stages: float) -> np.ndarray:
        j = int(math.floor(shift_stages))
        a = shift_stages - j
        i0 = self._shift_maps(j)[which]
        if a < 1e-9:
            return v[i0]
        i1 = self._shift_maps(j + 1)[which]
        return (1.0 - a) * v[i0] + a * v[i1]

    def initial_guess(self, x0: np.ndarray, psi: np.ndarray | None = None) -> np.ndarray:
        """Cold-start primal guess: hover controls rolled out through the RK4 model from x0
        (a dynamically consistent trajectory, so the first QP has no defects), zero slacks.
        Falls back to x0 held if the rollout is not finite."""
        H = self.H
        z = np.zeros(self.nz)
        z[self.oU:self.oS] = self._uref
        X = np.tile(x0, (H + 1, 1))
        if psi is not None:
            for k in range(H):
                X[k + 1] = np.asarray(self._F(X[k], self.u_hover, psi[k])).ravel()
            if not np.isfinite(X).all():
                X = np.tile(x0, (H + 1, 1))
        if not self.uses_image_states:
            X[:, IX_UI] = X[:, IX_VI] = 0.0
        z[self.oX:self.oU] = X.ravel()
        return z

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, psi: np.ndarray,
              elapsed_s: float | None = None) -> MPCSolution:
        """One RTI step.

        x0: (13,) measured relative state (wxyz quaternion). x_ref: (H+1, 13) reference (the
        quaternion entries only matter through q_x, q_y -> 0: level). psi: (H, 6) target motion
        Psi_k = [a_N, Omega_N]. elapsed_s: time since the previous call (default dt): the
        previous solution is shifted by elapsed_s / dt stages for the warm start.
        """
        H = self.H
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        psi = np.asarray(psi, dtype=float)
        if x0.shape != (NX,) or x_ref.shape != (H + 1, NX) or psi.shape != (H, 6):
            raise ValueError(f"shapes: x0 {x0.shape} (13,), x_ref {x_ref.shape} ({H + 1}, 13), "
                             f"psi {psi.shape} ({H}, 6)")
        t0 = time.perf_counter()
        if self._z_prev is None:
            z_ws = self.initial_guess(x0, psi if np.isfinite(psi).all() and np.isfinite(x0).all() else None)
            y_ws = np.zeros(self.m)
            n_iter = self.cfg.init_iterations
            cold = True
        else:
            cold = False
            shift = (self.dt if elapsed_s is None else max(float(elapsed_s), 0.0)) / self.dt
            shift = min(shift, float(H))
            z_ws = self._shifted(self._z_prev, 0, shift)
            y_ws = self._shifted(self._y_prev, 1, shift)
            n_iter = 1
        x0 = x0.copy()
        if not self.uses_image_states:
            x0[IX_UI] = x0[IX_VI] = 0.0
        if not cold:
            # q and -q are the same attitude, but the linearization is not sign-invariant: a
            # measurement that crosses the hemisphere (|q_w| ~ 0 at a relative yaw of ~180 deg,
            # then a canonicalizing estimator flips it) would make x0 inconsistent with the whole
            # warm-started plan. Keep x0's quaternion in the plan's hemisphere.
            q_ws = z_ws[self.oX + IX_Q.start:self.oX + IX_Q.stop]
            if float(np.dot(x0[IX_Q], q_ws)) < 0.0:
                x0[IX_Q] = -x0[IX_Q]
        x_ref = align_quaternion_reference(x_ref, x0[IX_Q])
        z_ws[self.oX:self.oX + NX] = x0
        # cost vector (scaled): only the state-reference part changes
        self._qs[self.oX:self.oU] = self._q_x_fac * x_ref.ravel()

        t_lin = time.perf_counter() - t0
        t_qp = t_ext = 0.0
        iters, osqp_status = 0, "not run"
        z = y = None
        ok = bool(np.isfinite(x0).all() and np.isfinite(x_ref).all() and np.isfinite(psi).all())
        solver = self._solver
        D = self._D
        so = self.cfg.osqp
        for it in range(n_iter if ok else 0):
            if cold:
                # cold start: loose tolerances for the first SQP iterations, the configured ones
                # for the last; a generous iteration cap, and the last iterate is accepted
                loose = it < n_iter - 1
                self._osqp.update_settings(
                    max_iter=max(self.cfg.cold_max_iter, so.max_iter),
                    eps_abs=max(so.eps_abs, 1e-2) if loose else so.eps_abs,
                    eps_rel=max(so.eps_rel, 1e-2) if loose else so.eps_rel)
            ta = time.perf_counter()
            lin_ok = self._linearize(z_ws, x0, psi)
            tb = time.perf_counter()
            t_lin += tb - ta
            if not lin_ok:
                ok, osqp_status = False, "non-finite linearization"
                break
            solver.update_data_vec(q=self._qs, l=self._l_step, u=self._u_step)
            solver.update_data_mat(P_x=None, P_i=None, A_x=self._Axs, A_i=None)
            solver.warm_start(z_ws / D, y_ws * self._y_to_s)
            solver.solve()
            info = solver.info
            st = info.status_val
            iters += int(info.iter)
            osqp_status = info.status
            tc = time.perf_counter()
            t_qp += tc - tb
            good = st == _OSQP_SOLVED or st == _OSQP_SOLVED_INACCURATE or (
                st == _OSQP_MAX_ITER and (self.cfg.accept_max_iter or cold))
            if good:
                z = solver.solution.x * D
                y = solver.solution.y / self._y_to_s
                good = bool(np.isfinite(z).all() and np.isfinite(y).all())
            if not good:
                ok = False
                break
            z_ws, y_ws = z, y
            t_ext += time.perf_counter() - tc

        if cold:
            self._osqp.update_settings(max_iter=so.max_iter, eps_abs=so.eps_abs, eps_rel=so.eps_rel)
        te = time.perf_counter()
        if ok and z is not None:
            self._z_prev, self._y_prev = z, y
            self._n_fail = 0
            X = z[self.oX:self.oU].reshape(H + 1, NX)
            # the input box is hard: remove OSQP's eps-level violations (ADMM is only eps-feasible)
            U = np.clip(z[self.oU:self.oS].reshape(H, NU), self._u_lo, self._u_hi)
            X, U = self._project_gimbal(X, U)
            S = z[self.oS:].reshape(H, self.ns)
            sol = MPCSolution(X, U, STATUS_OK, osqp_status, iters,
                              float(S.max()) if S.size else 0.0, slacks=S.copy())
        else:
            sol = self._fallback(x0, osqp_status, iters, elapsed_s)
        t_ext += time.perf_counter() - te
        sol.timing_ms = {
            "linearize": 1e3 * t_lin,
            "qp": 1e3 * t_qp,
            "extract": 1e3 * t_ext,
            "total": 1e3 * (time.perf_counter() - t0),
        }
        return sol

    # ------------------------------------------------------------------ internals

    def _project_gimbal(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the plan with the gimbal-angle bound made exact.

        The angle bound is a state row that OSQP meets only to its (scaled) tolerance, which the
        pixel-valued image rows make loose (~0.05 rad). theta is a pure integrator of theta_dot
        (exact under RK4), so limiting each planned rate to what keeps theta in range and
        re-integrating yields a plan (and a command) that respects the hard bound exactly.
        """
        X, U = X.copy(), U.copy()
        b, dt = self.bounds, self.dt
        th = X[0, IX_THETA]
        for k in range(U.shape[0]):
            lo = max(-b.theta_dot_max, (b.theta_min - th) / dt)
            hi = min(b.theta_dot_max, (b.theta_max - th) / dt)
            U[k, 4] = clamp(float(U[k, 4]), min(lo, hi), hi)
            th = th + dt * U[k, 4]
            X[k + 1, IX_THETA] = th
        return X, U

    def _linearize(self, z_ws: np.ndarray, x0: np.ndarray, psi: np.ndarray) -> bool:
        """Evaluate the stage linearization at the warm start and write the QP's varying values
        (scaled A entries, x0 / dynamics / depth bounds) in place. False if non-finite."""
        H = self.H
        X = z_ws[self.oX:self.oU].reshape(H + 1, NX)
        w = self.lin.inputs()
        w[:, :NX] = X[:H]
        w[0, :NX] = x0
        w[:, NX:NX + NU] = z_ws[self.oU:self.oS].reshape(H, NU)
        w[:, NX + NU:NX + NU + 6] = psi
        w[:, NX + NU + 6:NW_STAGE] = X[1:]
        out = self.lin.evaluate()
        if not np.isfinite(out).all():
            return False
        L = self.lin.layout
        Axs = self._Axs
        Axs[self._dest_A] = out[:, L.o_A] * self._fac_A
        Axs[self._dest_B] = out[:, L.o_B] * self._fac_B
        l, u = self._l_step, self._u_step
        l[self.r_x0:self.r_x0 + NX] = x0 * self._E_x0
        u[self.r_x0:self.r_x0 + NX] = l[self.r_x0:self.r_x0 + NX]
        c = out[:, L.o_c]
        if not self.uses_image_states:
            Axs[self._dest_A_img] = self._A_img_vals_s
            Axs[self._dest_B_img] = 0.0
            c = c.copy()
            c[:, IX_UI] = 0.0
            c[:, IX_VI] = 0.0
        seg = slice(self.r_dyn, self.r_dyn + NX * H)
        l[seg] = c.ravel() * self._E_dyn
        u[seg] = l[seg]
        if self._depth_row is not None:
            Axs[self._dest_J] = out[:, L.o_J] * self._fac_J
            l[self._depth_rows] = (self._depth_lb_base - out[:, L.o_d]) * self._E_depth
        return True

    def hover_command(self, x0: np.ndarray) -> np.ndarray:
        """Hover fallback command for the measured state x0: body rates that rotate the body z
        axis towards N's z (proportional, gain ``hover_level_gain``, clipped to the rate limit;
        no yaw rate), thrust g / cos(tilt) (clipped to the thrust box), gimbal still. With x0's
        attitude unknown (non-finite) it is the level hover [g, 0, 0, 0, 0]. Zero body rates
        alone would hold whatever tilt the UAV had when the QP failed and fly it away sideways
        while sinking."""
        u = self.u_hover.copy()
        q = np.asarray(x0, dtype=float)[IX_Q]
        nq = float(np.linalg.norm(q)) if np.isfinite(q).all() else 0.0
        if nq < 1e-6:
            return u
        w, x, y, z = q / nq
        # body z in N (third column of R_N_B) and N's z in B (third row of R_N_B)
        b3_z = 1.0 - 2.0 * (x * x + y * y)
        ez_B = np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), b3_z])
        # rotation axis taking body z onto ez_B, in B: e3 x ez_B = (-ez_B[1], ez_B[0], 0)
        k = self.cfg.hover_level_gain
        rate = self.bounds.rate_max
        u[1] = clamp(float(-k * ez_B[1]), -rate, rate)
        u[2] = clamp(float(k * ez_B[0]), -rate, rate)
        u[0] = clamp(float(GRAVITY_MPS2 / max(b3_z, 0.5)), self.bounds.thrust_min, self.bounds.thrust_max)
        return u

    def _fallback(self, x0: np.ndarray, osqp_status: str, iters: int, elapsed_s: float | None) -> MPCSolution:
        H = self.H
        self._n_fail += 1
        if self._z_prev is not None and self._n_fail <= self.cfg.max_shift_fallbacks:
            shift = (self.dt if elapsed_s is None else max(float(elapsed_s), 0.0)) / self.dt
            z = self._shifted(self._z_prev, 0, min(shift, float(H)))
            y = self._shifted(self._y_prev, 1, min(shift, float(H)))
            self._z_prev, self._y_prev = z, y
            X = z[self.oX:self.oU].reshape(H + 1, NX).copy()
            U = np.clip(z[self.oU:self.oS].reshape(H, NU), self._u_lo, self._u_hi)
            return MPCSolution(X, U, STATUS_FALLBACK_SHIFT, osqp_status, iters, float("nan"))
        # hover: level the UAV (body rates towards level, thrust holding altitude), gimbal still;
        # next call is a cold start
        self._z_prev = self._y_prev = None
        U = np.tile(self.hover_command(x0), (H, 1))
        X = np.tile(np.where(np.isfinite(x0), x0, 0.0), (H + 1, 1))
        return MPCSolution(X, U, STATUS_FALLBACK_HOVER, osqp_status, iters, float("nan"))
