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
elapsed time (fractional stages, linear interpolation).

Quaternions are wxyz (``common.model``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import osqp
import scipy.sparse as sp

from common.config import GRAVITY_MPS2, VehicleConfig
from common.model import IU_T, IX_Q, IX_THETA, IX_UI, IX_VI, NU, NX, ModelParams
from uav_agent.control.codegen import NW_STAGE, Linearization, get_linearization
from uav_agent.control.config import MPCConfig

STATUS_OK = "ok"
STATUS_FALLBACK_SHIFT = "fallback_shift"
STATUS_FALLBACK_HOVER = "fallback_hover"

_OSQP_SOLVED = 1
_OSQP_SOLVED_INACCURATE = 2
_OSQP_MAX_ITER = -2

IX_QX, IX_QY = IX_Q.start + 1, IX_Q.start + 2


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
        self._q = np.zeros(n)
        self._q[oS:] = np.tile(self._slack_l1, H)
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

        self._A_csc = sp.csc_matrix((self._Ax.copy(), self._A_indices, self._A_indptr), shape=(m, n))
        self._P_csc = self._P_matrix()
        self._setup_osqp()

    def _set_cost_arrays(self) -> None:
        cfg, H = self.cfg, self.H
        Q = np.zeros(NX)
        Q[0:3] = cfg.Q.position
        Q[3:6] = cfg.Q.velocity
        Q[IX_QX] = Q[IX_QY] = cfg.Q.tilt
        Q[IX_Q.start + 3] = cfg.Q.yaw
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

    def _P_diag(self) -> np.ndarray:
        # OSQP's cost is 1/2 z'Pz + q'z: P = 2 diag(weights)
        return 2.0 * np.concatenate([self._Qdiag_all.ravel(), np.tile(self._Rd, self.H),
                                     np.tile(self._slack_q, self.H)])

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
            rho=s.rho, sigma=s.sigma, alpha=s.alpha, scaling=s.scaling, verbose=s.verbose,
        )
        # placeholder values for the varying entries (pattern only matters)
        Ax0 = self._Ax.copy()
        Ax0[self._dest_A] = 1.0
        Ax0[self._dest_B] = 1.0
        Ax0[self._dest_J] = 1.0
        A0 = sp.csc_matrix((Ax0, self._A_indices, self._A_indptr), shape=(self.m, self.nz))
        self._osqp.setup(self._P_csc, self._q.copy(), A0, self._l.copy(), self._u.copy(), **settings)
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
        self._last_good: MPCSolution | None = None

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
        self._q[self.oS:] = np.tile(self._slack_l1, self.H)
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

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """Cold-start primal guess: x0 held over the horizon, hover controls, zero slacks."""
        z = np.zeros(self.nz)
        z[self.oX:self.oU] = np.tile(x0, self.H + 1)
        z[self.oU:self.oS] = self._uref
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
            z_ws = self.initial_guess(x0)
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
        if not self.uses_image_states:
            x0 = x0.copy()
            x0[IX_UI] = x0[IX_VI] = 0.0
        z_ws[self.oX:self.oX + NX] = x0

        # cost vector (reference part)
        q = self._q
        q[self.oX:self.oU] = -2.0 * (self._Qdiag_all * x_ref).ravel()
        q[self.oU:self.oS] = -2.0 * np.tile(self._Rd, H) * self._uref

        t_lin = t_qp = t_ext = 0.0
        status, iters, osqp_status = STATUS_OK, 0, "not run"
        z = y = None
        ok = bool(np.all(np.isfinite(x0)) and np.all(np.isfinite(x_ref)) and np.all(np.isfinite(psi)))
        if cold:
            self._osqp.update_settings(max_iter=max(self.cfg.cold_max_iter, self.cfg.osqp.max_iter))
        for it in range(n_iter if ok else 0):
            ta = time.perf_counter()
            lin_ok = self._linearize(z_ws, x0, psi)
            tb = time.perf_counter()
            t_lin += tb - ta
            if not lin_ok:
                ok, osqp_status = False, "non-finite linearization"
                break
            solver = self._solver
            solver.update_data_vec(q=q, l=self._l_step, u=self._u_step)
            solver.update_data_mat(P_x=None, P_i=None, A_x=self._Ax, A_i=None)
            solver.warm_start(z_ws, y_ws)
            solver.solve()
            info = solver.info
            st = info.status_val
            iters += int(info.iter)
            osqp_status = info.status
            tc = time.perf_counter()
            t_qp += tc - tb
            good = st in (_OSQP_SOLVED, _OSQP_SOLVED_INACCURATE) or (st == _OSQP_MAX_ITER and self.cfg.accept_max_iter)
            if good:
                z = np.array(solver.solution.x)
                y = np.array(solver.solution.y)
                good = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(y)))
            if not good:
                ok = False
                break
            z_ws, y_ws = z, y
            t_ext += time.perf_counter() - tc

        if cold:
            self._osqp.update_settings(max_iter=self.cfg.osqp.max_iter)
        te = time.perf_counter()
        if ok and z is not None:
            self._z_prev, self._y_prev = z, y
            self._n_fail = 0
            X = z[self.oX:self.oU].reshape(H + 1, NX)
            U = z[self.oU:self.oS].reshape(H, NU)
            S = z[self.oS:].reshape(H, self.ns)
            sol = MPCSolution(X.copy(), U.copy(), STATUS_OK, osqp_status, iters,
                              float(S.max()) if S.size else 0.0, slacks=S.copy())
            self._last_good = sol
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

    def _linearize(self, z_ws: np.ndarray, x0: np.ndarray, psi: np.ndarray) -> bool:
        H = self.H
        X = z_ws[self.oX:self.oU].reshape(H + 1, NX)
        U = z_ws[self.oU:self.oS].reshape(H, NU)
        w = self.lin.inputs()
        w[:, :NX] = X[:H]
        w[0, :NX] = x0
        w[:, NX:NX + NU] = U
        w[:, NX + NU:NX + NU + 6] = psi
        w[:, NX + NU + 6:NW_STAGE] = X[1:]
        out = self.lin.evaluate()
        L = self.lin.layout
        Anz = out[:, L.o_A]
        Bnz = out[:, L.o_B]
        c = out[:, L.o_c]
        if not self.uses_image_states:
            Anz = Anz.copy(); Bnz = Bnz.copy(); c = c.copy()
            Anz[:, self._A_img_mask] = self._A_img_vals
            Bnz[:, self._B_img_mask] = 0.0
            c[:, IX_UI] = 0.0
            c[:, IX_VI] = 0.0
        Ax = self._Ax
        Ax[self._dest_A] = -Anz
        Ax[self._dest_B] = -Bnz
        l = self._l.copy()
        u = self._u.copy()
        l[self.r_x0:self.r_x0 + NX] = x0
        u[self.r_x0:self.r_x0 + NX] = x0
        cf = c.ravel()
        l[self.r_dyn:self.r_dyn + NX * H] = cf
        u[self.r_dyn:self.r_dyn + NX * H] = cf
        if self._depth_row is not None:
            Ax[self._dest_J] = out[:, L.o_J]
            idx = self.r_soft + self._rows_per_stage * np.arange(H) + self._depth_row
            l[idx] = self._depth_lb_base - out[:, L.o_d]
        np.clip(l, -self._osqp_inf, self._osqp_inf, out=l)
        np.clip(u, -self._osqp_inf, self._osqp_inf, out=u)
        self._l_step, self._u_step = l, u
        return bool(np.all(np.isfinite(Ax)) and np.all(np.isfinite(cf)) and np.all(np.isfinite(l)))

    def _fallback(self, x0: np.ndarray, osqp_status: str, iters: int, elapsed_s: float | None) -> MPCSolution:
        H = self.H
        self._n_fail += 1
        if self._z_prev is not None and self._n_fail <= self.cfg.max_shift_fallbacks:
            shift = (self.dt if elapsed_s is None else max(float(elapsed_s), 0.0)) / self.dt
            z = self._shifted(self._z_prev, 0, min(shift, float(H)))
            y = self._shifted(self._y_prev, 1, min(shift, float(H)))
            self._z_prev, self._y_prev = z, y
            X = z[self.oX:self.oU].reshape(H + 1, NX).copy()
            U = z[self.oU:self.oS].reshape(H, NU).copy()
            return MPCSolution(X, U, STATUS_FALLBACK_SHIFT, osqp_status, iters, float("nan"))
        # hover: level-thrust, zero rates, gimbal still; next call is a cold start
        self._z_prev = self._y_prev = None
        U = np.tile(self.u_hover, (H, 1))
        X = np.tile(np.where(np.isfinite(x0), x0, 0.0), (H + 1, 1))
        return MPCSolution(X, U, STATUS_FALLBACK_HOVER, osqp_status, iters, float("nan"))
