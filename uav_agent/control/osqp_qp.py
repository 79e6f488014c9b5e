"""The MPC's QP on OSQP: one setup with a fixed sparsity, then per step value updates, a warm
start, a time limit and a solve. Knows nothing of the MPC; works on the scaled QP.

Uses OSQP's low-level solver handle (``OSQP._solver``) for the per-step calls: the wrapper's
``update``/``warm_start`` rebuild keyword dicts and check shapes on each call (tens of us here).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import osqp
import scipy.sparse as sp
from osqp.interface import SolverStatus

from uav_agent.control.config import OSQPSettings

ACCEPTED = frozenset({SolverStatus.OSQP_SOLVED, SolverStatus.OSQP_SOLVED_INACCURATE})
STOPPED_EARLY = frozenset({SolverStatus.OSQP_MAX_ITER_REACHED, SolverStatus.OSQP_TIME_LIMIT_REACHED})
TIME_LIMITED = SolverStatus.OSQP_TIME_LIMIT_REACHED
MIN_TIME_LIMIT_S = 1e-5  # OSQP treats time_limit 0 as "no limit"
OSQP_INFTY = float(osqp.OSQP().constant("OSQP_INFTY"))  # OSQP's "no bound"


@dataclass
class QPResult:
    """status: OSQP's SolverStatus; status_text: OSQP's own string; iterations; prim_res: the
    absolute primal residual |Ax - z|_inf of the scaled QP; x, y: the scaled primal and dual
    iterates (views into OSQP's buffers: copy before the next solve)."""

    status: SolverStatus
    status_text: str
    iterations: int
    prim_res: float
    x: np.ndarray
    y: np.ndarray


class OSQPQP:
    """OSQP on a QP with fixed P (diagonal) and A patterns.

    P_diag (n,), q (n,), A_indices/A_indptr (CSC pattern), Ax (values), l, u (m,): the scaled QP.
    """

    def __init__(self, settings: OSQPSettings, P_diag: np.ndarray, q: np.ndarray, A_indices: np.ndarray,
                 A_indptr: np.ndarray, Ax: np.ndarray, l: np.ndarray, u: np.ndarray):
        n, m = P_diag.size, l.size
        self.n, self.m = n, m
        self.settings = settings
        self._osqp = osqp.OSQP()
        P = sp.csc_matrix((P_diag, np.arange(n), np.arange(n + 1)), shape=(n, n))
        # placeholder values where a value may be 0 at setup (the pattern is what matters)
        A = sp.csc_matrix((np.where(Ax == 0.0, 1.0, Ax), A_indices, A_indptr), shape=(m, n))
        s = settings
        self._osqp.setup(
            P, q, A, self.clip_inf(l), self.clip_inf(u),
            eps_abs=s.eps_abs, eps_rel=s.eps_rel, eps_prim_inf=s.eps_prim_inf, eps_dual_inf=s.eps_dual_inf,
            max_iter=s.max_iter, check_termination=s.check_termination, warm_starting=s.warm_starting,
            polishing=s.polishing, adaptive_rho=s.adaptive_rho, adaptive_rho_interval=s.adaptive_rho_interval,
            rho=s.rho, sigma=s.sigma, alpha=s.alpha, verbose=s.verbose, check_dualgap=s.check_dualgap,
            scaling=0,  # the MPC's fixed scaling instead (uav_agent.control.scaling)
        )
        self._solver = self._osqp._solver
        self._settings = self._osqp.settings
        self._result_filter: Callable[[QPResult], QPResult] | None = None
        self._time_limit = None
        # OSQP counts its setup time into the first solve's time limit: solve once now (one
        # iteration) so the MPC's first step is measured from its own data update
        self._settings.max_iter = 1
        self._solver.update_settings(self._settings)
        self._solver.solve()
        self._settings.max_iter = s.max_iter
        self._solver.update_settings(self._settings)

    @staticmethod
    def clip_inf(v: np.ndarray) -> np.ndarray:
        """v with +-inf (and beyond) as OSQP's +-OSQP_INFTY."""
        return np.clip(v, -OSQP_INFTY, OSQP_INFTY)

    def update(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, Ax: np.ndarray) -> None:
        """New q, bounds and A values (same pattern); no bound is +-OSQP_INFTY (see clip_inf)."""
        self._solver.update_data_vec(q=q, l=l, u=u)
        self._solver.update_data_mat(P_x=None, P_i=None, A_x=Ax, A_i=None)

    def update_P(self, P_diag: np.ndarray) -> None:
        self._osqp.update(Px=P_diag)

    def set_limits(self, max_iter: int, eps_abs: float, eps_rel: float) -> None:
        """Iteration cap and tolerances (a cold start loosens them for its first iterations)."""
        st = self._settings
        if (st.max_iter, st.eps_abs, st.eps_rel) != (max_iter, eps_abs, eps_rel):
            st.max_iter, st.eps_abs, st.eps_rel = int(max_iter), float(eps_abs), float(eps_rel)
            self._solver.update_settings(st)

    def set_time_limit(self, seconds: float) -> None:
        """OSQP's wall-clock limit for the next solve, counted from the data update (s)."""
        t = max(float(seconds), MIN_TIME_LIMIT_S)
        if self._time_limit is None or abs(t - self._time_limit) > 1e-5:
            self._settings.time_limit = t
            self._solver.update_settings(self._settings)
            self._time_limit = t

    @property
    def time_limit_s(self) -> float:
        return float(self._settings.time_limit)

    def set_result_filter(self, fn: Callable[[QPResult], QPResult] | None) -> None:
        """Development only (``uav_agent.fault_injection``): ``fn`` sees, and may replace, every
        solve's result before the MPC does; None removes it."""
        self._result_filter = fn

    def solve(self, x_ws: np.ndarray, y_ws: np.ndarray) -> QPResult:
        """Warm-start with (x_ws, y_ws) (scaled) and solve."""
        self._solver.warm_start(x_ws, y_ws)
        self._solver.solve()
        info = self._solver.info
        sol = self._solver.solution
        r = QPResult(SolverStatus(info.status_val), info.status, int(info.iter), float(info.prim_res), sol.x, sol.y)
        return r if self._result_filter is None else self._result_filter(r)
