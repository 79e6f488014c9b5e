"""SQP real-time-iteration MPC on OSQP for the active-perception model (COPA and its baselines).

One QP per call, full-space (states and controls are variables), linearized at the previous plan
shifted by the elapsed time (``qp_layout`` has the rows):

    min  sum_k |X_k - xref_k|_Q^2 + |U_k - u_hover|_R^2 + |X_H - xref_H|_Qf^2 + sum l1 S + quad S^2
    s.t. X_0 = x0,  X_{k+1} = A_k X_k + B_k U_k + c_k           (RK4 of common.model, linearized)
         hard:  T_min <= T_k <= T/W g, |Omega_k| <= 1 rad/s, |theta_dot_k| <= max, theta in range
         soft:  FOV |u_I|, |v_I| <= u_max, v_max;  depth ^C p_N,z >= z_min;
                height floor p_z >= floor;  height barrier a_z + 2 lam v_z + lam^2 (p_z - floor) >= 0
                (a_z the step's mean vertical acceleration); envelope |a_W| <= a_max and
                |v_W| <= v_max in the world (v_W = [v_x,0,0] + Omega_N x p + v_B_in_N, v_x the UGV's
                predicted speed; a_W the mean of dv_W/dt over each step, N's rotation included)

Why which is hard or soft, and the priorities of the soft rows: ``uav_agent/control/config.py``.

Pieces, one job each: ``codegen`` (stage linearization, compiled), ``qp_layout`` (variables, rows,
sparsity, where each step's values go), ``cost`` (weights), ``scaling`` (each variable and row in
its own unit, so OSQP's tolerance means something in every row), ``osqp_qp`` (OSQP setup, update,
time limit, solve), ``fallback`` (shifted plan, then levelling hover). This module runs the RTI
step: warm start, linearize, solve, accept or fall back.

Each call writes only value arrays (A's values, l, u, q) through index maps built once and
warm-starts OSQP with the previous primal/dual solution shifted by the elapsed time (fractional
stages, linear interpolation). OSQP's time limit is what is left of ``step_budget_ms`` after the
linearization, so a step never overruns the control period. A cold start (first call, after reset
or hover fallback) starts from x0 held with hover controls and runs ``init_iterations`` SQP
iterations (loose tolerances first) within ``cold_step_budget_ms`` (one late cycle rather than a
hover that repeats itself: three SQP iterations from scratch take 8-12 ms here idle, the agent's
steps 6 ms). A cold start whose first QP the time limit still stopped falls back, and the next
step's cold start continues OSQP from that iterate (``cold_resume_steps`` in a row), so that cold
starts that never fit the budget alone still converge over a few steps.

Robustness on the real plant: x0's quaternion is put in the warm start's hemisphere (q and -q
are one attitude, the linearization is not sign-invariant; a measured relative yaw near 180 deg
flips sign with noise and used to stall OSQP for tens of steps and end in a crash); the hover
fallback levels the UAV (zero body rates would hold the tilt it had when the QP failed).

Quaternions are wxyz (``common.model``).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from common.config import VehicleConfig
from common.model import IX_Q, IX_UI, IX_VI, NU, NX, ModelParams
from common.rotations import align_quaternion_signs, in_hemisphere_of
from uav_agent.control import fallback as fb
from uav_agent.control.codegen import IW_VX, IW_XC, Linearization, get_linearization
from uav_agent.control.config import MPCConfig
from uav_agent.control.cost import U_HOVER, cost_weights, linear_term_factors
from uav_agent.control.limits import Bounds, mpc_bounds
from uav_agent.control.osqp_qp import ACCEPTED, OSQP_INFTY, STOPPED_EARLY, TIME_LIMITED, OSQPQP
from uav_agent.control.qp_layout import build_layout, soft_specs
from uav_agent.control.scaling import unit_scaling
from uav_agent.control.status import MPCStatus

__all__ = ["MPCSolver", "MPCSolution", "MPCStatus", "Bounds", "mpc_bounds", "align_quaternion_reference",
           "STATUS_OK", "STATUS_FALLBACK_SHIFT", "STATUS_FALLBACK_HOVER"]

STATUS_OK = MPCStatus.OK
STATUS_FALLBACK_SHIFT = MPCStatus.FALLBACK_SHIFT
STATUS_FALLBACK_HOVER = MPCStatus.FALLBACK_HOVER

IX_QX, IX_QY = IX_Q.start + 1, IX_Q.start + 2
COLD_LOOSE_EPS = 1e-2  # absolute tolerance of a cold start's first SQP iterations (scaled units)


def align_quaternion_reference(x_ref: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """x_ref (H+1, 13) with each reference quaternion in the hemisphere of its predecessor,
    starting from q0 (wxyz): the quadratic cost on (q - q_ref) is then a yaw/tilt error, not the
    distance between q and -q."""
    out = np.array(x_ref, dtype=float)
    out[:, IX_Q] = align_quaternion_signs(out[:, IX_Q], q0)
    return out


@dataclass
class MPCSolution:
    """Result of one MPC call.

    x: (H+1, 13) planned states (the QP's own solution); u: (H, 5) planned controls (the QP's,
    clipped into the hard input box to remove ADMM's eps-level excess); status: MPCStatus;
    osqp_status: OSQP's status string; iterations: OSQP iterations (0 if no QP ran); slack_max:
    largest soft-constraint slack (units of each constraint; NaN on a fallback); timing_ms:
    {'linearize', 'qp', 'extract', 'total'} in ms; slacks: (H, ns) in the order of
    ``MPCSolver.soft_kinds`` (None on a fallback).
    """

    x: np.ndarray
    u: np.ndarray
    status: MPCStatus
    osqp_status: str
    iterations: int
    slack_max: float
    timing_ms: dict = field(default_factory=dict)
    slacks: np.ndarray | None = None

    @property
    def u0(self) -> np.ndarray:
        return self.u[0]


class MPCSolver:
    """SQP-RTI MPC: ``solve(x0, x_ref, psi, elapsed_s, ugv_speed)`` -> :class:`MPCSolution`.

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
        self.u_hover = U_HOVER.copy()
        self.layout = L = build_layout(H, self.lin.layout, self.bounds, cfg, self.params.fx_px, self.params.fy_px)
        self.oX, self.oU, self.oW, self.oS = L.oX, L.oU, L.oW, L.oS
        self.nz, self.m, self.ns = L.nz, L.m, L.ns
        self.soft_kinds = L.soft_kinds
        self.weights = cost_weights(cfg, L.soft, (L.oS - L.oW) // H)
        self.scaling = unit_scaling(L, self.weights.P_diag(), self.weights.slack_l1)
        self._prepare_scaled()
        self.qp = OSQPQP(cfg.osqp, self._P_diag_s(), self._qs, L.A_indices, L.A_indptr, self._Axs,
                         self._l_s, self._u_s)
        self.fallback = fb.FallbackPolicy(cfg.max_shift_fallbacks)
        self._shift_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.reset()

    # ------------------------------------------------------------------ construction

    def _prepare_scaled(self) -> None:
        """Scaled constant arrays and the factors that scale each step's values in place."""
        L, S = self.layout, self.scaling
        self._D, self._E, self._c = S.D, S.E, S.c
        self._Axs = L.Ax * S.DE
        # (dest, src, factor) per group of linearized entries: Axs[dest] = out[:, src] * factor
        self._lin_entries = [(e.dest, e.src, e.sign * S.DE[e.dest]) for e in L.lin_entries]
        self._l_s = np.where(np.isfinite(L.l), L.l * S.E, -OSQP_INFTY)
        self._u_s = np.where(np.isfinite(L.u), L.u * S.E, OSQP_INFTY)
        # (targets, rows, scaled base, src, scaled sign): bound = base + sign * out[:, src]
        self._lin_bounds = []
        for b in L.lin_bounds:
            targets = {"l": (self._l_s,), "u": (self._u_s,), "both": (self._l_s, self._u_s)}[b.side]
            if not np.isfinite(b.base).all():
                raise AssertionError("a linearized row needs a finite bound")
            self._lin_bounds.append((targets, b.rows, b.base * S.E[b.rows], b.src, b.sign * S.E[b.rows]))
        self._E_x0 = S.E[L.r_x0:L.r_x0 + NX]
        self._E_dyn = S.E[L.r_dyn:L.r_dyn + NX * self.H].reshape(self.H, NX)
        self._y_to_s = S.dual_to_scaled()
        dA, vals, dB = L.image_decoupling
        self._img = (dA, -np.broadcast_to(vals, dA.shape) * S.DE[dA], dB)
        self._o_depth = self.lin.layout.rows["depth"].o_val.start
        self._set_q_scaled()

    def _P_diag_s(self) -> np.ndarray:
        return self.weights.P_diag() * self._c * self._D ** 2

    def _set_q_scaled(self) -> None:
        q_x_fac, q_rest = linear_term_factors(self.weights)
        cD = self._c * self._D
        self._q_x_fac = q_x_fac * cD[self.oX:self.oU]
        self._qs = np.zeros(self.nz)
        self._qs[self.oU:] = q_rest * cD[self.oU:]

    # ------------------------------------------------------------------ public

    @property
    def P_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.nz
        return np.arange(n), np.arange(n + 1)

    @property
    def A_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        return self.layout.A_indices.copy(), self.layout.A_indptr.copy()

    def reset(self) -> None:
        """Forget the previous solution (next call is a cold start)."""
        self._z_prev: np.ndarray | None = None
        self._y_prev: np.ndarray | None = None
        self._cold_resume: tuple[np.ndarray, np.ndarray, int] | None = None  # (x_s, y_s, steps)
        self.fallback.reset()

    def set_weights(self, cfg: MPCConfig) -> None:
        """Change the cost weights (same flags and horizon): updates P's values and q's L1 part."""
        keys = ("horizon", "gimbal", "image_cost", "fov_constraint", "depth_constraint",
                "envelope_constraint", "height_constraint")
        if any(getattr(cfg, k) != getattr(self.cfg, k) for k in keys):
            raise ValueError("set_weights cannot change the QP structure; build a new MPCSolver")
        self.cfg = cfg
        self.layout.soft[:] = soft_specs(cfg, self.params.fx_px, self.params.fy_px)
        self.weights = cost_weights(cfg, self.layout.soft, self.weights.n_aux)
        self._set_q_scaled()
        self.qp.update_P(self._P_diag_s())

    def _shift_maps(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        maps = self._shift_cache.get(j)
        if maps is None:
            maps = (self.layout.zblocks.shift_index(j), self.layout.rblocks.shift_index(j))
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

    def _shift_stages(self, elapsed_s: float | None) -> float:
        shift = (self.dt if elapsed_s is None else max(float(elapsed_s), 0.0)) / self.dt
        return min(shift, float(self.H))

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """Cold-start primal guess: x0 held at every stage, hover controls, zero slacks. (A hover
        rollout from x0 drifts far from a moving UAV's state, 4 m in 2 s at 2 m/s, where the
        linearized image states are meaningless; 8 of 40 random cold starts then failed.)"""
        H = self.H
        z = np.zeros(self.nz)
        z[self.oU:self.oW] = np.tile(self.u_hover, H)
        X = np.tile(np.where(np.isfinite(x0), x0, 0.0), (H + 1, 1))
        if not self.uses_image_states:
            X[:, IX_UI] = X[:, IX_VI] = 0.0
        z[self.oX:self.oU] = X.ravel()
        return z

    def hover_command(self, x0: np.ndarray) -> np.ndarray:
        """The levelling hover command for the measured state x0 (``fallback.hover_command``)."""
        return fb.hover_command(np.asarray(x0, dtype=float)[IX_Q], self.bounds, self.cfg.hover_level_gain)

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, psi: np.ndarray, elapsed_s: float | None = None,
              ugv_speed: np.ndarray | None = None) -> MPCSolution:
        """One RTI step.

        x0: (13,) measured relative state (wxyz quaternion). x_ref: (H+1, 13) reference (the
        quaternion entries only matter through q_x, q_y -> 0: level, and q_w, q_z with a yaw
        weight). psi: (H, 6) target motion Psi_k = [a_N, Omega_N]. elapsed_s: time since the
        previous call (default dt): the previous solution is shifted by elapsed_s / dt stages for
        the warm start. ugv_speed: (H+1,) UGV speed v_x (m/s) at t + k dt for the envelope's world
        speed (``common.model.ugv_speed_sequence``); None: 0 (the speed row then bounds the UAV's
        speed relative to a UGV at rest).
        """
        t0 = time.perf_counter()
        H = self.H
        x0 = np.asarray(x0, dtype=float)
        x_ref = np.asarray(x_ref, dtype=float)
        psi = np.asarray(psi, dtype=float)
        v_ugv = np.zeros(H + 1) if ugv_speed is None else np.asarray(ugv_speed, dtype=float)
        if x0.shape != (NX,) or x_ref.shape != (H + 1, NX) or psi.shape != (H, 6) or v_ugv.shape != (H + 1,):
            raise ValueError(f"shapes: x0 {x0.shape} (13,), x_ref {x_ref.shape} ({H + 1}, 13), "
                             f"psi {psi.shape} ({H}, 6), ugv_speed {v_ugv.shape} ({H + 1},)")
        ok = bool(np.isfinite(x0).all() and np.isfinite(x_ref).all() and np.isfinite(psi).all()
                  and np.isfinite(v_ugv).all())
        cold = self._z_prev is None
        resume = None  # OSQP's scaled iterates of the previous cold start, stopped by the time limit
        if cold:
            z_ws = self.initial_guess(x0)
            y_ws = np.zeros(self.m)
            n_iter = self.cfg.init_iterations
            if self._cold_resume is not None and self._cold_resume[2] < self.cfg.cold_resume_steps:
                resume = self._cold_resume
            self._cold_resume = None
        else:
            shift = self._shift_stages(elapsed_s)
            z_ws = self._shifted(self._z_prev, 0, shift)
            y_ws = self._shifted(self._y_prev, 1, shift)
            n_iter = 1
        x0 = x0.copy()
        if not self.uses_image_states:
            x0[IX_UI] = x0[IX_VI] = 0.0
        if not cold:
            # q and -q are the same attitude, but the linearization is not sign-invariant: keep
            # x0's quaternion in the warm-started plan's hemisphere (see the module docstring)
            x0[IX_Q] = in_hemisphere_of(x0[IX_Q], z_ws[self.oX + IX_Q.start:self.oX + IX_Q.stop])
        x_ref = align_quaternion_reference(x_ref, x0[IX_Q])
        z_ws[self.oX:self.oX + NX] = x0
        self._qs[self.oX:self.oU] = self._q_x_fac * x_ref.ravel()

        budget_ms = self.cfg.step_budget_ms
        if cold and self.cfg.cold_step_budget_ms is not None and budget_ms is not None:
            budget_ms = self.cfg.cold_step_budget_ms
        budget_s = math.inf if budget_ms is None else 1e-3 * budget_ms
        so = self.cfg.osqp
        t_lin = time.perf_counter() - t0
        t_qp = t_ext = 0.0
        iters, osqp_status = 0, "not run"
        z = y = None
        for it in range(n_iter if ok else 0):
            ta = time.perf_counter()
            if it > 0 and ta - t0 >= budget_s:
                break  # a cold start out of time keeps its last accepted iterate
            if cold:
                # loose tolerances for a cold start's first SQP iterations, the configured ones
                # for the last; a generous iteration cap (the time limit bounds it)
                loose = it < n_iter - 1
                self.qp.set_limits(max(self.cfg.cold_max_iter, so.max_iter),
                                   max(so.eps_abs, COLD_LOOSE_EPS) if loose else so.eps_abs, so.eps_rel)
            lin_ok = self._linearize(z_ws, x0, psi, v_ugv)
            tb = time.perf_counter()
            t_lin += tb - ta
            if not lin_ok:
                ok, osqp_status = False, "non-finite linearization"
                break
            if math.isfinite(budget_s):
                self.qp.set_time_limit(budget_s - (tb - t0))
            self.qp.update(self._qs, self._l_s, self._u_s, self._Axs)
            if it == 0 and resume is not None:
                res = self.qp.solve(resume[0], resume[1])  # ADMM goes on where the last step stopped
            else:
                res = self.qp.solve(z_ws / self._D, y_ws * self._y_to_s)
            iters += res.iterations
            osqp_status = res.status_text
            tc = time.perf_counter()
            t_qp += tc - tb
            # an iterate stopped by the iteration cap or the time limit is not a solution (on a
            # cold start it may still violate x0 by decimetres): the fallback answers instead
            good = res.status in ACCEPTED or (res.status in STOPPED_EARLY and self.cfg.accept_max_iter)
            # the relative tolerance grows with the iterate: an iterate that has blown up can pass
            # it; its absolute primal residual (scaled, i.e. in each row's unit) cannot
            good = good and res.prim_res <= so.max_primal_residual
            if good:
                z_new = res.x * self._D
                y_new = res.y / self._y_to_s
                good = bool(np.isfinite(z_new).all() and np.isfinite(y_new).all())
            if not good:
                if z is None:
                    ok = False
                    if (cold and res.status == TIME_LIMITED
                            and np.isfinite(res.x).all() and np.isfinite(res.y).all()):
                        # the same cold QP (x0 held, hover controls) barely changes in a step:
                        # the next one continues this iterate instead of starting over, so a
                        # loaded machine, on which no cold start fits the budget, still converges
                        self._cold_resume = (res.x.copy(), res.y.copy(), 1 if resume is None else resume[2] + 1)
                break
            z, y = z_new, y_new
            z_ws, y_ws = z, y
            t_ext += time.perf_counter() - tc

        if cold:
            self.qp.set_limits(so.max_iter, so.eps_abs, so.eps_rel)
        te = time.perf_counter()
        if ok and z is not None:
            self._z_prev, self._y_prev = z, y
            self.fallback.on_success()
            X = z[self.oX:self.oU].reshape(H + 1, NX)
            # the input box is hard: remove OSQP's eps-level excess (ADMM is only eps-feasible)
            U = np.clip(z[self.oU:self.oW].reshape(H, NU), self.layout.u_lo, self.layout.u_hi)
            S = z[self.oS:].reshape(H, self.ns)
            sol = MPCSolution(X, U, MPCStatus.OK, osqp_status, iters,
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

    def _linearize(self, z_ws: np.ndarray, x0: np.ndarray, psi: np.ndarray, v_ugv: np.ndarray) -> bool:
        """Evaluate the stage linearization at the warm start and write the QP's varying values
        (scaled A entries, x0 / dynamics / linearized-row bounds) in place. False if any value
        the QP would use is non-finite."""
        H = self.H
        X = z_ws[self.oX:self.oU].reshape(H + 1, NX)
        w = self.lin.inputs()
        w[:, :NX] = X[:H]
        w[0, :NX] = x0
        w[:, NX:NX + NU] = z_ws[self.oU:self.oW].reshape(H, NU)
        w[:, NX + NU:IW_XC] = psi
        w[:, IW_XC:IW_VX] = X[1:]
        w[:, IW_VX] = v_ugv[:H]
        out = self.lin.evaluate()
        Axs = self._Axs
        for dest, src, fac in self._lin_entries:
            Axs[dest] = out[:, src] * fac
        L = self.lin.layout
        c = out[:, L.o_c]
        dA, vals, dB = self._img
        if not self.uses_image_states:
            hold = slice(None)
        else:
            # the image dynamics are singular at zero depth (1 / ^C p_N,z^2): where the plan puts
            # the target (nearly) behind the camera at either end of a step, hold the image
            # states over that step instead of linearizing there (the FOV rows' slacks and the
            # depth row still act on the plan)
            near = out[:, self._o_depth] < self.bounds.z_min  # depth of X_{k+1}
            hold = near.copy()
            hold[1:] |= near[:-1]  # depth of X_k, k >= 1 (X_0 is the measured state)
            if not hold.any():
                hold = None
        if hold is not None:
            Axs[dA[hold]] = vals[hold]
            Axs[dB[hold]] = 0.0
            c = c.copy()
            c[hold, IX_UI] = 0.0
            c[hold, IX_VI] = 0.0
        l, u, lay = self._l_s, self._u_s, self.layout
        l[lay.r_x0:lay.r_x0 + NX] = x0 * self._E_x0
        u[lay.r_x0:lay.r_x0 + NX] = l[lay.r_x0:lay.r_x0 + NX]
        seg = slice(lay.r_dyn, lay.r_dyn + NX * H)
        l[seg] = (c * self._E_dyn).ravel()
        u[seg] = l[seg]
        for targets, rows, base_s, src, sE in self._lin_bounds:
            val = base_s + out[:, src] * sE  # finite bases: checked at construction
            for arr in targets:
                arr[rows] = val
        # non-finite values confined to held image rows have been overwritten above
        return bool(np.isfinite(Axs).all() and np.isfinite(l).all() and np.isfinite(u).all())

    def _fallback(self, x0: np.ndarray, osqp_status: str, iters: int, elapsed_s: float | None) -> MPCSolution:
        H = self.H
        if self.fallback.on_failure(self._z_prev is not None) == "shift":
            shift = self._shift_stages(elapsed_s)
            z = self._shifted(self._z_prev, 0, shift)
            y = self._shifted(self._y_prev, 1, shift)
            self._z_prev, self._y_prev = z, y
            X = z[self.oX:self.oU].reshape(H + 1, NX).copy()
            U = np.clip(z[self.oU:self.oW].reshape(H, NU), self.layout.u_lo, self.layout.u_hi)
            return MPCSolution(X, U, MPCStatus.FALLBACK_SHIFT, osqp_status, iters, float("nan"))
        # hover: level the UAV (body rates towards level, thrust holding altitude), gimbal still;
        # next call is a cold start
        self._z_prev = self._y_prev = None
        U = np.tile(self.hover_command(x0), (H, 1))
        X = np.tile(np.where(np.isfinite(x0), x0, 0.0), (H + 1, 1))
        return MPCSolution(X, U, MPCStatus.FALLBACK_HOVER, osqp_status, iters, float("nan"))
