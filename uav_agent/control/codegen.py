"""Stage-wise linearization of the RK4 model for the MPC, code-generated and compiled once.

``build_linearization(params, dt, H)`` returns a :class:`Linearization` that evaluates, for all
H stages in one call (a CasADi ``Function.map(H)``):

    x_next_k = F(xbar_k, ubar_k, psi_k)                       (13,)
    A_k, B_k = dF/dx, dF/du at (xbar_k, ubar_k, psi_k)       (nonzeros of CasADi's pattern)
    c_k      = x_next_k - A_k xbar_k - B_k ubar_k            (13,) affine term of the dynamics

and, for each constraint function h (m_h,) of :data:`ROW_NAMES` (the QP's linearized rows),
its value, its Jacobians (nonzeros, triplet patterns) with respect to x_k, the next state xc_k
and u_k, and its affine term d = h - Jx x - Jxc xc - Ju u, so h ~ Jx x_k + Jxc x_{k+1} + Ju u_k + d:

    depth    ^C p_N,z (xc_k)                                      (1,)   m      (target in front)
    accel    [R_z(w dt) v_W(xc_k) - v_W(x_k)] / dt                (3,)   m/s^2  (envelope)
    speed    sqrt(|v_W(xc_k)|^2 + eps_v^2)                        (1,)   m/s    (envelope)

v_W(x) = [v_x, 0, 0] + Omega_N x p + v (``common.model.inertial_velocity``) is B's world velocity
in N's axes; R_z(w dt) turns N's axes at t_{k+1} into those at t_k (N yaws by w dt over the
step), so the bracket is B's world acceleration averaged over the step: what the dynamics produce
over the whole interval, exactly the 0.1 s-window acceleration the experiments measure, and
linear in the states (the linearization is exact); the QP bounds it through auxiliary variables
(``qp_layout``). ``facet_normals`` are the octagon's facet normals of the horizontal envelope
(fixed facets: a tangent half-space of the norm at the plan's own direction left the tangent
directions free, and SQP then jumped between bang-bang plans). The UGV
speed v_x (stage input, at t_k) is carried to t_{k+1} with psi_k's a_x, as
``common.model.ugv_speed_sequence`` does. ``xc_k`` is the point where the rows on the next state
are linearized (the caller passes xbar_{k+1}). The speed norm is smoothed by eps
(:data:`NORM_SMOOTHING`) so its gradient exists at zero. Everything comes from ``common.model``
(rk4_step, target_in_camera, inertial_velocity): no second copy of the equations.

The mapped function is generated to C, compiled with gcc into a shared library cached on disk
(``$COPA_CACHE_DIR`` or ``$XDG_CACHE_HOME/copa`` or ``~/.cache/copa``, key: SHA-256 of the
generated source and the compiler flags), loaded with ``casadi.external`` (checked against the
CasADi VM once) and called through ctypes with preallocated numpy buffers: the casadi.external
call costs ~200 us of argument conversion per call here, the direct call ~50 us for all 20
stages. Without gcc, a warning is issued and the CasADi VM is used (about 30x slower).
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from common.model import IP_A, IP_OMEGA, NP, NU, NX, ModelParams, inertial_velocity, rk4_step, target_in_camera

log = logging.getLogger(__name__)

CFLAGS = ("-O3", "-fPIC", "-shared")
NW_STAGE = NX + NU + NP + NX + 1  # per-stage input: xbar, ubar, psi, xc, v_x (UGV speed at t_k)
IW_XC = NX + NU + NP  # offset of xc in a stage's input
IW_VX = IW_XC + NX  # offset of v_x

# Smoothing of the speed norm (m/s): a numerical regularization so the gradient exists at zero,
# not a tuning parameter (it tightens the bound by ~eps^2 / (2 bound) = 4e-4 m/s).
NORM_SMOOTHING = {"speed": 0.1}
ACCEL_FACETS = 8  # facets of the horizontal acceleration polygon (a regular octagon)
ROW_NAMES = ("depth", "accel", "speed")


def cache_dir() -> Path:
    """Where compiled code lives: $COPA_CACHE_DIR, else $XDG_CACHE_HOME/copa, else ~/.cache/copa."""
    env = os.environ.get("COPA_CACHE_DIR")
    if env:
        return Path(env) / "codegen"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "copa" / "codegen"


def _nz_col(M: ca.SX) -> ca.SX:
    return ca.vertcat(*M.nonzeros()) if M.nnz() else ca.SX(0, 1)


@dataclass(frozen=True)
class RowLayout:
    """One linearized row group (n rows) in a stage's output: values at ``o_val``, Jacobian
    nonzeros w.r.t. x_k at ``o_Jx`` with triplet pattern (``Jx_rows``, ``Jx_cols``), likewise
    w.r.t. the next state x_{k+1} (``Jxc``) and u_k (``Ju``), affine terms at ``o_d``."""

    n: int
    o_val: slice
    o_Jx: slice
    Jx_rows: np.ndarray
    Jx_cols: np.ndarray
    o_Jxc: slice
    Jxc_rows: np.ndarray
    Jxc_cols: np.ndarray
    o_Ju: slice
    Ju_rows: np.ndarray
    Ju_cols: np.ndarray
    o_d: slice


@dataclass(frozen=True)
class StageLayout:
    """Row offsets and sparsity of one stage's output column (all numpy int arrays)."""

    A_rows: np.ndarray
    A_cols: np.ndarray
    B_rows: np.ndarray
    B_cols: np.ndarray
    o_xnext: slice
    o_A: slice
    o_B: slice
    o_c: slice
    rows: dict  # name -> RowLayout, names of ROW_NAMES
    n_out: int


def facet_normals(n: int = ACCEL_FACETS) -> np.ndarray:
    """(n, 2) unit normals of a regular n-gon's facets, the first along +x."""
    a = 2.0 * np.pi * np.arange(n) / n
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def mean_world_acceleration(x, psi, xc, vx, dt: float):
    """B's world acceleration averaged over a step, in N's axes at t_k (3,), m/s^2: x, xc the
    states at t_k and t_{k+1}, vx the UGV speed at t_k (see the module docstring)."""
    w_z = psi[IP_OMEGA][2]
    vw_k = inertial_velocity(x, psi, vx)
    vw_next = inertial_velocity(xc, psi, vx + dt * psi[IP_A][0])
    c_w, s_w = ca.cos(w_z * dt), ca.sin(w_z * dt)
    Rz = ca.vertcat(ca.horzcat(c_w, -s_w, 0), ca.horzcat(s_w, c_w, 0), ca.horzcat(0, 0, 1))
    return (Rz @ vw_next - vw_k) / dt


def row_functions(x, psi, xc, vx, params: ModelParams, dt: float) -> dict:
    """The rows of :data:`ROW_NAMES` as CasADi expressions of x_k, psi_k, the next state xc and
    the UGV speed vx at t_k (SX or MX; the IPOPT reference uses the same ones)."""
    a = mean_world_acceleration(x, psi, xc, vx, dt)
    vw_next = inertial_velocity(xc, psi, vx + dt * psi[IP_A][0])
    eps_v = NORM_SMOOTHING["speed"]
    return {
        "depth": target_in_camera(xc, params)[2],
        "accel": a,
        "speed": ca.sqrt(ca.sumsqr(vw_next) + eps_v * eps_v),
    }


def _stage_function(params: ModelParams, dt: float) -> tuple[ca.Function, StageLayout]:
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    psi = ca.SX.sym("psi", NP)
    xc = ca.SX.sym("xc", NX)
    vx = ca.SX.sym("vx", 1)
    xn = rk4_step(x, u, psi, dt, params)
    A = ca.jacobian(xn, x)
    B = ca.jacobian(xn, u)
    c = xn - ca.mtimes(A, x) - ca.mtimes(B, u)
    exprs = row_functions(x, psi, xc, vx, params, dt)
    parts = [xn, _nz_col(A), _nz_col(B), c]
    o = 0
    o_xn = slice(o, o + NX); o += NX
    o_A = slice(o, o + A.nnz()); o += A.nnz()
    o_B = slice(o, o + B.nnz()); o += B.nnz()
    o_c = slice(o, o + NX); o += NX
    rows = {}
    for name in ROW_NAMES:
        h = exprs[name]
        nh = h.shape[0]
        Jx, Jxc, Ju = ca.jacobian(h, x), ca.jacobian(h, xc), ca.jacobian(h, u)
        d = h - ca.mtimes(Jx, x) - ca.mtimes(Jxc, xc) - ca.mtimes(Ju, u)
        trip = [tuple(np.asarray(v, dtype=np.int64) for v in J.sparsity().get_triplet()) for J in (Jx, Jxc, Ju)]
        o_val = slice(o, o + nh); o += nh
        o_Jx = slice(o, o + Jx.nnz()); o += Jx.nnz()
        o_Jxc = slice(o, o + Jxc.nnz()); o += Jxc.nnz()
        o_Ju = slice(o, o + Ju.nnz()); o += Ju.nnz()
        o_d = slice(o, o + nh); o += nh
        rows[name] = RowLayout(nh, o_val, o_Jx, *trip[0], o_Jxc, *trip[1], o_Ju, *trip[2], o_d)
        parts += [h, _nz_col(Jx), _nz_col(Jxc), _nz_col(Ju), d]
    Ar, Ac = A.sparsity().get_triplet()
    Br, Bc = B.sparsity().get_triplet()
    layout = StageLayout(np.asarray(Ar), np.asarray(Ac), np.asarray(Br), np.asarray(Bc),
                         o_xn, o_A, o_B, o_c, rows, o)
    fun = ca.Function("copa_stage", [x, u, psi, xc, vx], [ca.vertcat(*parts)])
    return fun, layout


class _CtypesFunction:
    """Direct call of a CasADi-generated C function with one dense input and one dense output."""

    def __init__(self, so_path: Path, name: str, n_in: int, n_out: int):
        self._lib = ctypes.CDLL(str(so_path))
        fn = getattr(self._lib, name)
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        work = getattr(self._lib, name + "_work")
        ci = ctypes.c_longlong
        sz = [ci(), ci(), ci(), ci()]
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise RuntimeError(f"{name}_work failed")
        sz_arg, sz_res, sz_iw, sz_w = (max(int(s.value), 1) for s in sz)
        self._iw = np.zeros(sz_iw, dtype=np.int64)
        self._w = np.zeros(sz_w)
        self.inp = np.zeros(n_in)
        self.out = np.zeros(n_out)
        self._arg = (ctypes.c_void_p * sz_arg)()
        self._res = (ctypes.c_void_p * sz_res)()
        self._arg[0] = self.inp.ctypes.data
        self._res[0] = self.out.ctypes.data
        self._fn = fn
        self._call_args = (
            ctypes.cast(self._arg, ctypes.c_void_p),
            ctypes.cast(self._res, ctypes.c_void_p),
            self._iw.ctypes.data,
            self._w.ctypes.data,
            0,
        )

    def __call__(self) -> np.ndarray:
        """Evaluate on ``self.inp`` (write the input there first); returns ``self.out`` (reused)."""
        if self._fn(*self._call_args) != 0:
            raise RuntimeError("generated linearization failed")
        return self.out


def _compile(src: str, name: str) -> Path | None:
    if shutil.which("gcc") is None:
        warnings.warn("gcc not found: the MPC linearization runs in the CasADi VM (slow)", RuntimeWarning)
        return None
    key = hashlib.sha256((src + " ".join(CFLAGS) + ca.__version__).encode()).hexdigest()[:20]
    d = cache_dir()
    so = d / f"{name}_{key}.so"
    if so.exists():
        return so
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=d) as tmp:
            c_file = Path(tmp) / f"{name}.c"
            c_file.write_text(src)
            tmp_so = Path(tmp) / f"{name}.so"
            subprocess.run(["gcc", *CFLAGS, str(c_file), "-o", str(tmp_so), "-lm"],
                           check=True, capture_output=True, text=True)
            os.replace(tmp_so, so)  # atomic: concurrent builders race harmlessly
        log.info("compiled %s", so)
        return so
    except (OSError, subprocess.CalledProcessError) as err:
        detail = getattr(err, "stderr", "") or str(err)
        warnings.warn(f"compiling the MPC linearization failed ({detail.strip()[:200]}); "
                      "using the CasADi VM (slow)", RuntimeWarning)
        return None


class Linearization:
    """All-stage linearization. Write inputs with :meth:`inputs`, call :meth:`evaluate`.

    ``inputs()`` is a (H, 38) view [xbar (13), ubar (5), psi (6), xc (13), v_x (1)] per stage;
    ``evaluate()`` returns a (H, n_out) array (rows per stage, see ``layout``), reused between
    calls. ``compiled`` says whether the gcc-compiled code runs (else the CasADi VM).
    """

    def __init__(self, params: ModelParams, dt: float, horizon: int, codegen: bool = True):
        self.horizon = int(horizon)
        stage, self.layout = _stage_function(params, dt)
        H = self.horizon
        mapped = stage.map(H)
        W = ca.MX.sym("w", NW_STAGE * H)
        Wr = ca.reshape(W, NW_STAGE, H)
        o = mapped(Wr[:NX, :], Wr[NX:NX + NU, :], Wr[NX + NU:IW_XC, :], Wr[IW_XC:IW_VX, :], Wr[IW_VX:, :])
        name = f"copa_lin_h{H}"
        self.function = ca.Function(name, [W], [ca.vec(o)])
        self.compiled = False
        self._ct: _CtypesFunction | None = None
        self._buf_in = np.zeros(NW_STAGE * H)
        if codegen:
            cg = ca.CodeGenerator(name + ".c", {"with_header": False})
            cg.add(self.function)
            so = _compile(cg.dump(), name)
            if so is not None:
                self._load(so, name)

    def _load(self, so: Path, name: str) -> None:
        ext = ca.external(self.function.name(), str(so))
        ct = _CtypesFunction(so, name, NW_STAGE * self.horizon, self.layout.n_out * self.horizon)
        # one check against the VM at a generic point
        rng = np.random.default_rng(0)
        w = rng.normal(0.0, 0.3, (self.horizon, NW_STAGE))
        w[:, 6] += 1.0
        w[:, IW_XC + 6] += 1.0
        w[:, 2] += 2.0
        w[:, IW_XC + 2] += 2.0
        w[:, NX] += 9.81
        ref = np.asarray(self.function(w.ravel())).ravel()
        via_ext = np.asarray(ext(w.ravel())).ravel()
        ct.inp[:] = w.ravel()
        via_ct = ct().copy()
        scale = 1.0 + np.abs(ref)
        if not (np.all(np.abs(via_ext - ref) <= 1e-9 * scale) and np.all(np.abs(via_ct - ref) <= 1e-9 * scale)):
            warnings.warn("compiled MPC linearization disagrees with the CasADi VM; using the VM", RuntimeWarning)
            return
        self._external = ext
        self._ct = ct
        self._buf_in = ct.inp
        self.compiled = True

    def inputs(self) -> np.ndarray:
        return self._buf_in.reshape(self.horizon, NW_STAGE)

    def evaluate(self) -> np.ndarray:
        if self._ct is not None:
            out = self._ct()
        else:
            out = np.asarray(self.function(self._buf_in)).ravel()
        return out.reshape(self.horizon, self.layout.n_out)


def build_linearization(params: ModelParams, dt: float, horizon: int, codegen: bool = True) -> Linearization:
    return Linearization(params, dt, horizon, codegen)


_CACHE: dict[tuple, Linearization] = {}


def get_linearization(params: ModelParams, dt: float, horizon: int, codegen: bool = True) -> Linearization:
    """Process-wide shared :class:`Linearization` per (params, dt, horizon, codegen).

    Its buffers are reused by every solver that shares it: fine for solvers called one after the
    other in one thread (the simulation loop, the benchmark); not for concurrent threads.
    """
    key = (params, float(dt), int(horizon), bool(codegen))
    lin = _CACHE.get(key)
    if lin is None:
        lin = _CACHE[key] = Linearization(params, dt, horizon, codegen)
    return lin
