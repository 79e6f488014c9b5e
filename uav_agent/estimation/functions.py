"""CasADi functions of the error-state filter, built from ``common.model``'s symbolic blocks.

Nothing here restates the dynamics: the state step is ``common.model.rk4_step`` (the MPC's RK4
of f_Psi, with a symbolic step length), its error-state Jacobians are CasADi derivatives of
``common.model.dynamics``, and the measurement models are ``target_in_camera``,
``gimbal_rotation``, ``quat_to_rot`` and ``project``.

Error state (10): d = [dp (3, m, N), dv (3, m/s, N), dphi (3, rad, N), dtheta (rad)] with
    p = p_hat + dp,  v = v_hat + dv,  R_N_B = Exp(dphi) R_N_B_hat,  theta = theta_hat + dtheta
(a left, N-frame perturbation of the attitude: dphi_z is the relative-yaw error). (u_I, v_I)
carry no error state: they are a function of the pose.

Calls go through CasADi's buffer interface (``Function.buffer``) on preallocated numpy arrays:
the usual ``f(numpy...)`` call costs ~20 us of conversion here, the buffered one ~1-4 us.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from common.model import (
    IX_P,
    IX_Q,
    IX_THETA,
    IX_UI,
    IX_V,
    IX_VI,
    NP,
    NU,
    NX,
    ModelParams,
    dynamics,
    gimbal_rotation,
    project,
    quat_mul,
    quat_to_rot,
    rk4_step,
    target_in_camera,
)
from common.rotations import skew as skew_np

NE_BASE = 10
IE_P = slice(0, 3)
IE_V = slice(3, 6)
IE_PHI = slice(6, 9)
IE_THETA = 9
IE_BIAS = slice(10, 13)
ERROR_STATE_NAMES = ("dpx", "dpy", "dpz", "dvx", "dvy", "dvz", "dphix", "dphiy", "dphiz", "dtheta",
                     "dbx", "dby", "dbz")


def boxplus_sym(x, d):
    """x (13) [+] d (10): the nominal state moved by an error (symbolic, first-order exact)."""
    phi = d[6:9]
    dq = ca.vertcat(1, 0.5 * phi) / ca.sqrt(1 + 0.25 * ca.dot(phi, phi))
    q = quat_mul(dq, x[IX_Q])
    return ca.vertcat(x[IX_P] + d[0:3], x[IX_V] + d[3:6], q, x[10], x[11], x[IX_THETA] + d[9])


def boxminus_sym(a, b):
    """a [-] b (10): the error taking b to a, first-order exact (symbolic)."""
    qb_inv = ca.vertcat(b[6], -b[7], -b[8], -b[9])
    dq = quat_mul(a[IX_Q], qb_inv)
    return ca.vertcat(a[IX_P] - b[IX_P], a[IX_V] - b[IX_V], 2 * dq[1:4], a[IX_THETA] - b[IX_THETA])


def euler_velocity_jump(p_B_in_N: np.ndarray, v_B_in_N: np.ndarray, d_omega_N: np.ndarray):
    """The paper's -[beta]x p term of eq. (1) (N's angular acceleration), which the MPC's
    reduced-order f_Psi omits, integrated over a step of Omega_N by d_omega_N (3,) rad/s held as
    a zero-order hold: v_B_in_N jumps by -d_omega_N x p_B_in_N (exact for a step, since the
    integral of beta is the step; p does not move during it). Returns (v_new (3,), J (3, 3) =
    d v_new / d p). Without it, a UGV that starts turning at 0.5 rad/s leaves the relative
    velocity of a UAV 1 m off-centre 0.5 m/s wrong (see README.md)."""
    J = -skew_np(d_omega_N)
    return v_B_in_N + J @ p_B_in_N, J


def _vee_of_skew_part(M):
    """eps with M ~ I + [eps]x (for M = R R_hat^T near I)."""
    return 0.5 * ca.vertcat(M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1])


class _Buffered:
    """A CasADi Function evaluated in place on numpy buffers: write ``inp[i]``, call, read ``out[i]``.

    Matrices are Fortran-ordered because CasADi stores column-major."""

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self._flat: list[np.ndarray] = []  # the memory CasADi reads and writes (kept alive here)
        self.inp = [self._alloc(fn.size_in(i)) for i in range(fn.n_in())]
        self.out = [self._alloc(fn.size_out(i)) for i in range(fn.n_out())]
        self._buf, self._eval = fn.buffer()
        n_in = fn.n_in()
        for i, flat in enumerate(self._flat):
            if i < n_in:
                self._buf.set_arg(i, memoryview(flat))
            else:
                self._buf.set_res(i - n_in, memoryview(flat))

    def _alloc(self, shape: tuple[int, int]) -> np.ndarray:
        flat = np.zeros(shape[0] * shape[1])
        self._flat.append(flat)
        return flat if shape[1] == 1 else flat.reshape(shape, order="F")

    def __call__(self):
        self._eval()
        return self.out


class ErrorStateModel:
    """The filter's numeric functions for one ``ModelParams``, error-state size ne = 10 + n_bias.

    ``step(s, u, psi, h)`` -> (x_next (13,), Phi (ne, ne), Qd (ne, ne)) for s = [x (13), b (n_bias)]:
    x_next = common.model.rk4_step(x, u, psi - [b, 0], h) (the MPC's RK4; the bias b in N adds
    to the relative acceleration, i.e. enters as a_N - b) except (u_I, v_I), passed through; Phi = I + A h + (A h)^2 / 2 with A the
    continuous error-state Jacobian d(d_dot)/dd at x (from common.model.dynamics);
    Qd = G diag(q) G^T h with G = d(d_dot)/d(u, psi) and q = [q_u (5), q_psi (6)] the input noise
    PSDs, plus q_bias h on the bias block (a random walk).
    ``tag(x)`` -> (R_C_N (3, 3), p_N_in_C (3,), H (6, ne)) with H the Jacobian of
    [Log(R_C_N(x [+] d) R_C_N(x)^T); p_N_in_C(x [+] d)] at d = 0.
    ``tilt(x)`` -> (R_N_B^T e_z (3,), H (3, ne)): N's up axis in B (the level UGV's gravity direction).
    ``image(x)`` -> ((u_I, v_I) (2,), H (2, ne)): the projection of N's origin (px).
    Returned arrays are views of reused buffers: copy what must outlive the next call.
    """

    def __init__(self, params: ModelParams, n_bias: int = 0, q_u=(0.0,) * NU, q_psi=(0.0,) * NP,
                 q_bias: float = 0.0):
        if n_bias not in (0, 3):
            raise ValueError("n_bias must be 0 or 3")
        self.params = params
        self.n_bias = n_bias
        self.ne = ne = NE_BASE + n_bias
        x = ca.SX.sym("x", NX)
        b = ca.SX.sym("b", n_bias)
        u = ca.SX.sym("u", NU)
        psi = ca.SX.sym("psi", NP)
        h = ca.SX.sym("h")
        d = ca.SX.sym("d", NE_BASE)
        du = ca.SX.sym("du", NU)
        dpsi = ca.SX.sym("dpsi", NP)
        eps = ca.SX.sym("eps")
        zero = ca.vertcat(d, du, dpsi)

        psi_eff = ca.vertcat(psi[0:3] - b, psi[3:6]) if n_bias else psi
        x_next = rk4_step(x, u, psi_eff, h, params)
        # (u_I, v_I) feed nothing else in f_Psi and the filter recomputes them from the pose:
        # keeping them out of the output lets CasADi drop their (costly) image-rate terms
        x_next = ca.vertcat(x_next[:IX_UI], x[IX_UI], x[IX_VI], x_next[IX_THETA])
        # d/dt of the error along the flow: e(eps) = (x [+] d + eps f(x [+] d, u + du, psi + dpsi))
        # [-] (x + eps f(x, u, psi)); its eps-derivative at eps = 0 is d_dot, linear in (d, du, dpsi).
        xp = boxplus_sym(x, d)
        e = boxminus_sym(xp + eps * dynamics(xp, u + du, psi_eff + dpsi, params),
                         x + eps * dynamics(x, u, psi_eff, params))
        J = ca.jacobian(ca.jacobian(e, eps), zero)
        J = ca.substitute(ca.substitute(J, eps, ca.SX(0)), zero, ca.SX.zeros(zero.shape))
        A10, G = J[:, :NE_BASE], J[:, NE_BASE:]
        A = ca.SX(ne, ne)
        A[:NE_BASE, :NE_BASE] = A10
        if n_bias:
            A[:NE_BASE, NE_BASE:] = -G[:, NU:NU + 3]  # d(d_dot)/db = -d(d_dot)/da_N
        Ah = A * h
        Phi = ca.SX.eye(ne) + Ah + 0.5 * (Ah @ Ah)
        q = ca.DM(list(q_u) + list(q_psi))
        Qd = ca.SX(ne, ne)
        Qd[:NE_BASE, :NE_BASE] = (G @ ca.diag(q) @ G.T) * h
        if n_bias:
            Qd[NE_BASE:, NE_BASE:] = ca.SX.eye(3) * (q_bias * h)
        self._step = _Buffered(ca.Function("est_step", [x, b, u, psi, h], [x_next, ca.densify(Phi), ca.densify(Qd)]))

        R_C_N = gimbal_rotation(x[IX_THETA]) @ quat_to_rot(x[IX_Q]).T
        p_C = target_in_camera(x, params)
        xd = boxplus_sym(x, d)

        def jac(r):  # d r(x [+] d) / d at d = 0, padded with zero bias columns
            Hd = ca.substitute(ca.jacobian(r, d), d, ca.SX.zeros(NE_BASE))
            return ca.densify(ca.horzcat(Hd, ca.SX(Hd.shape[0], n_bias)))

        R_C_N_d = gimbal_rotation(xd[IX_THETA]) @ quat_to_rot(xd[IX_Q]).T
        H_tag = jac(ca.vertcat(_vee_of_skew_part(R_C_N_d @ R_C_N.T), target_in_camera(xd, params)))
        self._tag = _Buffered(ca.Function("est_tag", [x], [R_C_N, p_C, H_tag]))

        e_z = ca.DM([0.0, 0.0, 1.0])
        self._tilt = _Buffered(ca.Function(
            "est_tilt", [x], [quat_to_rot(x[IX_Q]).T @ e_z, jac(quat_to_rot(xd[IX_Q]).T @ e_z)]))
        self._image = _Buffered(ca.Function(
            "est_image", [x], [project(p_C, params), jac(project(target_in_camera(xd, params), params))]))

    def step(self, s: np.ndarray, u: np.ndarray, psi: np.ndarray, h: float):
        f = self._step
        f.inp[0][:] = s[:NX]
        if self.n_bias:
            f.inp[1][:] = s[NX:]
        f.inp[2][:] = u
        f.inp[3][:] = psi
        f.inp[4][0] = h
        return f()

    def tag(self, x: np.ndarray):
        f = self._tag
        f.inp[0][:] = x[:NX]
        return f()

    def tilt(self, x: np.ndarray):
        f = self._tilt
        f.inp[0][:] = x[:NX]
        return f()

    def image(self, x: np.ndarray):
        f = self._image
        f.inp[0][:] = x[:NX]
        return f()
