"""The MPC's optimal control problem in casadi.Opti solved by IPOPT (benchmark reference).

Same cost (Q, R, Q_final, uref = hover), same hard bounds, same soft constraints and penalties
as :class:`uav_agent.control.mpc.MPCSolver` -- taken from an MPCSolver instance so the two cannot
drift apart -- but the dynamics and the nonlinear rows (depth, height barrier, envelope) are the exact
ones (RK4 of ``common.model``, ``codegen.row_functions``), solved to convergence by IPOPT each call, warm-started from its previous
solution (primal and constraint multipliers, shifted by one stage). This is what a Python user
would otherwise write; ``bench.py`` times both on the same problem sequence.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from common.model import IX_P, IX_THETA, IX_UI, IX_V, IX_VI, NP, NU, NX, ActivePerceptionModel
from uav_agent.control.codegen import facet_normals, row_functions
from uav_agent.control.mpc import MPCSolver


class IpoptMPC:
    """``solve(x0, x_ref, psi, elapsed_s, ugv_speed) -> (u (H, 5), x (H+1, 13), info)`` with info
    {'status', 'iter', 'time_ms', 'success'}."""

    def __init__(self, solver: MPCSolver, ipopt_options: dict | None = None):
        self.H = H = solver.H
        self.dt = solver.dt
        b = solver.bounds
        params = solver.params
        model = ActivePerceptionModel(params, solver.dt)
        opti = ca.Opti()
        X = opti.variable(NX, H + 1)
        U = opti.variable(NU, H)
        ns = solver.ns
        S = opti.variable(ns, H) if ns else None
        x0 = opti.parameter(NX)
        xref = opti.parameter(NX, H + 1)
        psi = opti.parameter(NP, H)
        v_ugv = opti.parameter(1, H + 1)
        w = solver.weights
        Qall = w.Q_all  # (H+1, 13), Q_final in the last row
        Rd = w.R
        uref = solver.u_hover
        cost = 0
        for k in range(H + 1):
            e = X[:, k] - xref[:, k]
            cost += ca.dot(ca.DM(Qall[k]) * e, e)
        for k in range(H):
            du = U[:, k] - ca.DM(uref)
            cost += ca.dot(ca.DM(Rd) * du, du)
        if ns:
            l1 = ca.DM(w.slack_l1)
            sq = ca.DM(w.slack_quad)
            for k in range(H):
                cost += ca.dot(l1, S[:, k]) + ca.dot(sq * S[:, k], S[:, k])
        opti.minimize(cost)
        opti.subject_to(X[:, 0] == x0)
        decouple = not solver.uses_image_states
        for k in range(H):
            xn = model.F(X[:, k], U[:, k], psi[:, k])
            if decouple:
                xn = ca.vertcat(xn[:IX_UI], X[IX_UI:IX_VI + 1, k], xn[IX_VI + 1:])
            opti.subject_to(X[:, k + 1] == xn)
        opti.subject_to(opti.bounded(b.thrust_min, U[0, :], b.thrust_max))
        opti.subject_to(opti.bounded(-b.rate_max, U[1:4, :], b.rate_max))
        if b.theta_dot_max > 0:
            opti.subject_to(opti.bounded(-b.theta_dot_max, U[4, :], b.theta_dot_max))
        else:
            opti.subject_to(U[4, :] == 0)
        if b.theta_max > b.theta_min:
            opti.subject_to(opti.bounded(b.theta_min, X[IX_THETA, 1:], b.theta_max))
        else:
            opti.subject_to(X[IX_THETA, 1:] == b.theta_min)
        lam = b.barrier_rate
        dt = solver.dt
        pz, vz = IX_P.start + 2, IX_V.start + 2
        for j, kind in enumerate(solver.soft_kinds):
            for k in range(H):
                s = S[j, k]
                xk, xn = X[:, k], X[:, k + 1]
                rows = row_functions(xk, psi[:, k], xn, v_ugv[0, k], params, dt)
                if kind in ("u", "v"):
                    ix, bound = (IX_UI, b.u_max) if kind == "u" else (IX_VI, b.v_max)
                    opti.subject_to(xn[ix] - s <= bound)
                    opti.subject_to(xn[ix] + s >= -bound)
                elif kind == "depth":
                    opti.subject_to(rows["depth"] + s >= b.z_min)
                elif kind == "floor":
                    opti.subject_to(xn[pz] + s >= b.height_floor)
                elif kind == "barrier":
                    a_z = (xn[vz] - xk[vz]) / dt
                    opti.subject_to(a_z + 2 * lam * xk[vz] + lam * lam * (xk[pz] - b.height_floor) + s >= 0)
                elif kind == "accel_h":
                    opti.subject_to(ca.DM(facet_normals()) @ rows["accel"][0:2] - s <= b.accel_h_facet)
                elif kind == "accel_v":
                    opti.subject_to(rows["accel"][2] - s <= b.accel_v_max)
                    opti.subject_to(rows["accel"][2] + s >= -b.accel_v_max)
                elif kind == "speed":
                    opti.subject_to(rows["speed"] - s <= b.speed_max)
                else:
                    raise AssertionError(f"soft kind {kind!r} has no IPOPT counterpart")
        if ns:
            opti.subject_to(ca.vec(S) >= 0)
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": 200, "ipopt.tol": 1e-6, "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": 1e-3}
        if ipopt_options:
            opts.update(ipopt_options)
        opti.solver("ipopt", opts)
        self.opti, self.X, self.U, self.S = opti, X, U, S
        self.p_x0, self.p_xref, self.p_psi, self.p_v_ugv = x0, xref, psi, v_ugv
        self._prev = None
        self._solver = solver

    def reset(self) -> None:
        self._prev = None

    def solve(self, x0: np.ndarray, x_ref: np.ndarray, psi: np.ndarray, elapsed_s: float | None = None,
              ugv_speed: np.ndarray | None = None):
        """x0 (13,), x_ref (H+1, 13), psi (H, 6), ugv_speed (H+1,) m/s (None: 0) as
        ``MPCSolver.solve``; elapsed_s since the previous call (default dt): the warm start is the
        previous solution shifted by round(elapsed_s / dt) stages."""
        H = self.H
        j = 1 if elapsed_s is None else int(round(max(elapsed_s, 0.0) / self.dt))
        opti = self.opti
        opti.set_value(self.p_x0, x0)
        opti.set_value(self.p_xref, np.asarray(x_ref).T)
        opti.set_value(self.p_psi, np.asarray(psi).T)
        opti.set_value(self.p_v_ugv, np.zeros((1, H + 1)) if ugv_speed is None else np.asarray(ugv_speed)[None, :])
        if self._prev is None:
            Xg = np.tile(np.asarray(x0)[:, None], (1, H + 1))
            Ug = np.tile(self._solver.u_hover[:, None], (1, H))
            opti.set_initial(self.X, Xg)
            opti.set_initial(self.U, Ug)
            if self.S is not None:
                opti.set_initial(self.S, 0.0)
        else:
            Xp, Up, Sp, lam = self._prev
            def sh(M):
                if j <= 0:
                    return M.copy()
                jj = min(j, M.shape[1] - 1)
                return np.concatenate([M[:, jj:], np.repeat(M[:, -1:], jj, axis=1)], axis=1)

            Xg = sh(Xp)
            Xg[:, 0] = x0
            opti.set_initial(self.X, Xg)
            opti.set_initial(self.U, sh(Up))
            if self.S is not None:
                opti.set_initial(self.S, sh(Sp))
            opti.set_initial(opti.lam_g, lam)
        t0 = time.perf_counter()
        try:
            sol = opti.solve_limited()
            stats = opti.stats()
            Xs, Us = np.asarray(sol.value(self.X)), np.asarray(sol.value(self.U))
            Ss = np.asarray(sol.value(self.S)).reshape(self.S.shape) if self.S is not None else None
            lam = np.asarray(sol.value(opti.lam_g)).ravel()
            ok = bool(stats.get("success", False))
        except RuntimeError:
            stats = opti.stats()
            ok = False
            Xs = Us = Ss = lam = None
        t_ms = 1e3 * (time.perf_counter() - t0)
        if Xs is not None and np.all(np.isfinite(Us)):
            self._prev = (Xs, Us, Ss if Ss is not None else np.zeros((0, H)), lam)
        else:
            self._prev = None
            Us = np.tile(self._solver.u_hover, (H, 1)).T
            Xs = np.tile(np.asarray(x0)[:, None], (1, H + 1))
        info = {"status": stats.get("return_status", "?"), "iter": int(stats.get("iter_count", -1)),
                "time_ms": t_ms, "success": ok}
        return Us.T, Xs.T, info

