"""Layout of the MPC's QP: variables, rows, the fixed sparsity pattern and the index maps that say
where each step's values go. Built once per solver (:func:`build_layout`); plain data afterwards.

Variables, z = [X_0 .. X_H (13 each), U_0 .. U_{H-1} (5 each), W_0 .. W_{H-1} (2 each, with the
envelope), S_0 .. S_{H-1} (ns each)]. W_k is the horizontal part of B's world acceleration
averaged over step k, in N's axes at t_k (m/s^2): an auxiliary variable so the envelope's 8
facets act on 2 variables instead of on p and v at two stages each (that coupling filled the KKT
factor: 2.4x OSQP's time per iteration). The vertical part is (v_z,k+1 - v_z,k) / dt (N is level).
Rows, stage-major inside each block (k = 0 .. H-1; "next" is X_{k+1}):

    x0      X_0 = x0                                                    13       equality
    dyn     X_{k+1} - A_k X_k - B_k U_k = c_k                          H x 13   equality
    acc     W_k - [R_z v_W(X_next) - v_W(X_k)]_xy / dt = 0  (``codegen``)  H x 2    equality
    u       T_min <= T_k <= T_max, |Omega_k| <= Omega_max, |thd_k| <= thd_max  hard
    theta   theta_min <= theta_{k+1} <= theta_max                      H        hard
    soft    one group per soft kind (``SOFT_KINDS``) and stage, each with its slack s >= 0:
      u, v     |u_I,next| <= u_max + s, |v_I,next| <= v_max + s        (2 rows each, px)
      depth    Jz X_next + d_z >= z_min - s           ^C p_N,z linearized (m)
      floor    p_z,next >= floor - s                  height in N (m)
      barrier  (v_z,next - v_z,k)/dt + 2 lam v_z,k + lam^2 (p_z,k - floor) >= -s   (m/s^2)
      accel_h  n_i . W_k,xy <= a_max + s, i = 1..8    horizontal: an octagon around
               |a_xy| <= a_max (m/s^2)
      accel_v  |(v_z,next - v_z,k) / dt| <= a_v + s   vertical (m/s^2)
      speed    |v_W(X_next)| <= v_max + s             world speed, linearized (m/s)
    slack   S >= 0                                                     H x ns

The linearized entries (A_k, B_k, the rows' gradients) and bounds (c_k, the rows' affine terms)
are written each step from the stage linearization (``codegen``) through ``lin_entries`` and
``lin_bounds``; everything else is constant.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from common.model import IX_P, IX_THETA, IX_UI, IX_V, IX_VI, NU, NX
from uav_agent.control.codegen import ACCEL_FACETS, StageLayout, facet_normals
from uav_agent.control.config import MPCConfig, QPUnits
from uav_agent.control.limits import Bounds

IX_PZ = IX_P.start + 2
IX_VZ = IX_V.start + 2

# soft kind -> rows per slack; the order is the slack order within a stage
SOFT_KINDS = {"u": 2, "v": 2, "depth": 1, "floor": 1, "barrier": 1, "accel_h": ACCEL_FACETS, "accel_v": 2,
              "speed": 1}


@dataclass(frozen=True)
class SoftSpec:
    """One soft constraint kind: its unit (scaling of its row and slack) and penalty weights."""

    kind: str
    unit: float
    l1: float
    quad: float


def soft_specs(cfg: MPCConfig, fx_px: float, fy_px: float) -> list[SoftSpec]:
    """The soft kinds ``cfg`` enables, in ``SOFT_KINDS`` order."""
    w, un = cfg.soft, cfg.units
    out = []
    if cfg.fov_constraint:
        out += [SoftSpec("u", fx_px, w.fov_l1, w.fov_quad), SoftSpec("v", fy_px, w.fov_l1, w.fov_quad)]
    if cfg.depth_constraint:
        out.append(SoftSpec("depth", un.depth_m, w.depth_l1, w.depth_quad))
    if cfg.height_constraint:
        out.append(SoftSpec("floor", un.height_m, w.floor_l1, w.floor_quad))
        out.append(SoftSpec("barrier", un.accel_m_s2, w.barrier_l1, w.barrier_quad))
    if cfg.envelope_constraint:
        out.append(SoftSpec("accel_h", un.accel_m_s2, w.accel_l1, w.accel_quad))
        out.append(SoftSpec("accel_v", un.accel_m_s2, w.accel_l1, w.accel_quad))
        out.append(SoftSpec("speed", un.speed_m_s, w.speed_l1, w.speed_quad))
    return out


class Blocks:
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
        """idx such that v[idx] is v moved j stages earlier (the last stage repeated)."""
        idx = np.arange(self.size)
        for start, n, w in self.blocks:
            k = np.minimum(np.arange(n) + j, n - 1)
            idx[start:start + n * w] = (start + k[:, None] * w + np.arange(w)[None, :]).ravel()
        for start, w, fn in self.special:
            idx[start:start + w] = fn(j)
        return idx


@dataclass
class LinEntries:
    """A-matrix entries written each step: Ax[dest] = out[:, src] * sign (before scaling)."""

    dest: np.ndarray  # (H, n) positions in the CSC data array
    src: np.ndarray  # (n,) columns of the stage linearization output
    sign: float


@dataclass
class LinBound:
    """Row bounds written each step: bound[rows] = base + sign * out[:, src] (before scaling)."""

    rows: np.ndarray  # (H, n)
    side: str  # 'l', 'u' or 'both' (an equality row)
    base: np.ndarray  # (H, n)
    src: np.ndarray  # (n,) columns of the stage linearization output (the affine terms)
    sign: float = -1.0


@dataclass
class QPLayout:
    """The QP's structure (see the module docstring). Index fields are numpy int arrays."""

    H: int
    nz: int
    m: int
    oX: int
    oU: int
    oW: int
    oS: int
    soft: list[SoftSpec]
    r_x0: int
    r_dyn: int
    r_acc: int
    r_u: int
    r_th: int
    r_soft: int
    r_sl: int
    A_indices: np.ndarray
    A_indptr: np.ndarray
    Ax: np.ndarray  # constant values (varying entries hold 0)
    l: np.ndarray  # constant bounds (+-inf where none; varying ones hold placeholders)
    u: np.ndarray
    u_lo: np.ndarray  # (5,) hard input box
    u_hi: np.ndarray
    var_unit: np.ndarray  # (nz,) characteristic magnitude of each variable
    row_unit: np.ndarray  # (m,) characteristic magnitude of each row
    dest_A: np.ndarray  # (H, nA) dynamics entries
    dest_B: np.ndarray  # (H, nB)
    lin_entries: list[LinEntries]
    lin_bounds: list[LinBound]
    soft_rows: dict  # kind -> (H, rows per slack) row indices
    image_decoupling: tuple  # (dest_A_img (H, n), values (n,), dest_B_img (H, n)): image rows held
    zblocks: Blocks = field(repr=False, default=None)
    rblocks: Blocks = field(repr=False, default=None)

    @property
    def ns(self) -> int:
        return len(self.soft)

    @property
    def soft_kinds(self) -> list[str]:
        return [s.kind for s in self.soft]

    @property
    def col_of_entry(self) -> np.ndarray:
        return np.repeat(np.arange(self.nz), np.diff(self.A_indptr))


def state_units(units: QPUnits, fx_px: float, fy_px: float) -> np.ndarray:
    """(13,) characteristic magnitude of each state (image states: the focal lengths)."""
    s = np.empty(NX)
    s[0:3] = units.position_m
    s[3:6] = units.velocity_m_s
    s[6:10] = units.quaternion
    s[IX_UI], s[IX_VI] = fx_px, fy_px
    s[IX_THETA] = units.gimbal_angle_rad
    return s


def control_units(units: QPUnits) -> np.ndarray:
    """(5,) characteristic magnitude of each control."""
    return np.array([units.thrust_m_s2, units.body_rate_rad_s, units.body_rate_rad_s,
                     units.body_rate_rad_s, units.gimbal_rate_rad_s])


def build_layout(H: int, lin: StageLayout, bounds: Bounds, cfg: MPCConfig, fx_px: float,
                 fy_px: float) -> QPLayout:
    """The QP layout of ``cfg`` (flags, soft weights' kinds, units) over horizon H."""
    b = bounds
    soft = soft_specs(cfg, fx_px, fy_px)
    ns = len(soft)
    rows_per_stage = sum(SOFT_KINDS[s.kind] for s in soft)

    nW = 2 if cfg.envelope_constraint else 0
    zb = Blocks()
    oX = zb.add(H + 1, NX)
    oU = zb.add(H, NU)
    oW = zb.add(H, nW)
    oS = zb.add(H, ns)
    n = zb.size

    rb = Blocks()
    holder: list[int] = []
    r_x0 = rb.add_special(NX, lambda j: (np.arange(NX) if j == 0
                                         else holder[0] + NX * min(j - 1, H - 1) + np.arange(NX)))
    r_dyn = rb.add(H, NX)
    holder.append(r_dyn)
    r_acc = rb.add(H, nW)
    r_u = rb.add(H, NU)
    r_th = rb.add(H, 1)
    r_soft = rb.add(H, rows_per_stage)
    r_sl = rb.add(H, ns)
    m = rb.size

    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    tags: list[np.ndarray] = []  # 0 constant, i > 0: sources[i - 1]
    sources: list[tuple[np.ndarray, float]] = []  # (src columns (n,), sign)
    K = np.arange(H)

    def put(r, c, v=0.0, src=None, sign=1.0):
        r = np.broadcast_to(np.asarray(r), np.broadcast_shapes(np.shape(r), np.shape(c)))
        c = np.broadcast_to(np.asarray(c), r.shape)
        rows.append(r.ravel()); cols.append(c.ravel())
        vals.append(np.broadcast_to(np.asarray(v, float), r.shape).ravel().copy())
        if src is None:
            tags.append(np.zeros(r.size, dtype=np.int64))
        else:
            sources.append((np.asarray(src), float(sign)))
            tags.append(np.full(r.size, len(sources), dtype=np.int64))

    def xcol(stage, ix):  # column of state ix at stage (array of stages)
        return oX + NX * np.asarray(stage)[..., None] + np.asarray(ix)[None, :] if np.ndim(ix) else \
            oX + NX * np.asarray(stage) + ix

    def ucol(stage, iu):
        return oU + NU * np.asarray(stage)[..., None] + np.asarray(iu)[None, :] if np.ndim(iu) else \
            oU + NU * np.asarray(stage) + iu

    # x0 and dynamics
    put(r_x0 + np.arange(NX), oX + np.arange(NX), 1.0)
    r_d = r_dyn + NX * K[:, None]
    put(r_d + np.arange(NX)[None, :], xcol(K + 1, np.arange(NX)), 1.0)
    put(r_d + lin.A_rows[None, :], xcol(K, lin.A_cols), src=np.arange(lin.o_A.start, lin.o_A.stop), sign=-1.0)
    tag_A = len(sources)
    put(r_d + lin.B_rows[None, :], ucol(K, lin.B_cols), src=np.arange(lin.o_B.start, lin.o_B.stop), sign=-1.0)
    tag_B = len(sources)
    lin_bounds: list[LinBound] = []
    if nW:
        # W_k - (Jx X_k + Jxc X_{k+1}) = d_k: the linearization of the (linear) mean acceleration's
        # horizontal components (the codegen row's first two)
        row = lin.rows["accel"]
        r_a = r_acc + nW * K[:, None]
        put(r_a + np.arange(nW)[None, :], oW + nW * K[:, None] + np.arange(nW)[None, :], 1.0)
        for J_rows, J_cols, o_J, stage in ((row.Jx_rows, row.Jx_cols, row.o_Jx, K),
                                           (row.Jxc_rows, row.Jxc_cols, row.o_Jxc, K + 1)):
            keep = J_rows < nW
            src = np.arange(o_J.start, o_J.stop)[keep]
            put(r_a + J_rows[keep][None, :], xcol(stage, J_cols[keep]), src=src, sign=-1.0)
        rows_acc = r_a + np.arange(nW)[None, :]
        lin_bounds.append(LinBound(rows_acc, "both", np.zeros(rows_acc.shape), np.arange(row.o_d.start, row.o_d.start + nW),
                                   sign=1.0))
    # hard boxes
    put(r_u + np.arange(NU * H), oU + np.arange(NU * H), 1.0)
    put(r_th + K, xcol(K + 1, IX_THETA), 1.0)

    l = np.zeros(m)
    u = np.zeros(m)
    u_lo = np.array([b.thrust_min, -b.rate_max, -b.rate_max, -b.rate_max, -b.theta_dot_max])
    u_hi = np.array([b.thrust_max, b.rate_max, b.rate_max, b.rate_max, b.theta_dot_max])
    l[r_u:r_u + NU * H], u[r_u:r_u + NU * H] = np.tile(u_lo, H), np.tile(u_hi, H)
    l[r_th:r_th + H], u[r_th:r_th + H] = b.theta_min, b.theta_max

    # soft rows
    soft_rows: dict[str, np.ndarray] = {}
    lam = b.barrier_rate
    dt = cfg.dt_s
    rr = 0
    for j, spec in enumerate(soft):
        s_col = oS + ns * K + j
        nrow = SOFT_KINDS[spec.kind]
        r = r_soft + rows_per_stage * K + rr
        soft_rows[spec.kind] = r[:, None] + np.arange(nrow)[None, :]
        kind = spec.kind
        if kind in ("u", "v"):
            ix = IX_UI if kind == "u" else IX_VI
            bound = b.u_max if kind == "u" else b.v_max
            put(r, xcol(K + 1, ix), 1.0); put(r, s_col, -1.0)          # x - s <= bound
            put(r + 1, xcol(K + 1, ix), 1.0); put(r + 1, s_col, 1.0)   # x + s >= -bound
            l[r], u[r] = -np.inf, bound
            l[r + 1], u[r + 1] = -bound, np.inf
        elif kind == "floor":
            put(r, xcol(K + 1, IX_PZ), 1.0); put(r, s_col, 1.0)
            l[r], u[r] = b.height_floor, np.inf
        elif kind == "barrier":
            # discrete-time barrier on the step's mean vertical acceleration (v_z,k+1 - v_z,k)/dt:
            # (v_z,k+1 - v_z,k)/dt + 2 lam v_z,k + lam^2 p_z,k >= lam^2 floor (at k = 0: x0's)
            put(r, xcol(K + 1, IX_VZ), 1.0 / dt)
            put(r, xcol(K, IX_VZ), 2.0 * lam - 1.0 / dt)
            put(r, xcol(K, IX_PZ), lam * lam)
            put(r, s_col, 1.0)
            l[r], u[r] = lam * lam * b.height_floor, np.inf
        elif kind == "accel_h":
            rk = r[:, None] + np.arange(nrow)[None, :]
            n_f = facet_normals()
            w_col = oW + nW * K
            put(rk, w_col[:, None], n_f[None, :, 0])
            put(rk, w_col[:, None] + 1, n_f[None, :, 1])
            put(rk, np.broadcast_to(s_col[:, None], rk.shape), -1.0)
            l[rk], u[rk] = -np.inf, b.accel_h_facet
        elif kind == "accel_v":
            a_v = b.accel_v_max
            for rr_, sgn, lo, hi in ((r, -1.0, -np.inf, a_v), (r + 1, 1.0, -a_v, np.inf)):
                put(rr_, xcol(K + 1, IX_VZ), 1.0 / dt)
                put(rr_, xcol(K, IX_VZ), -1.0 / dt)
                put(rr_, s_col, sgn)
                l[rr_], u[rr_] = lo, hi
        else:
            row = lin.rows[kind]
            rk = r[:, None] + np.arange(row.n)[None, :]  # (H, n) rows of this group
            for J_rows, J_cols, o_J, stage in ((row.Jx_rows, row.Jx_cols, row.o_Jx, K),
                                               (row.Jxc_rows, row.Jxc_cols, row.o_Jxc, K + 1)):
                if J_cols.size:
                    put(r[:, None] + J_rows[None, :], xcol(stage, J_cols), src=np.arange(o_J.start, o_J.stop))
            if row.Ju_cols.size:
                put(r[:, None] + row.Ju_rows[None, :], ucol(K, row.Ju_cols),
                    src=np.arange(row.o_Ju.start, row.o_Ju.stop))
            sgn = 1.0 if kind == "depth" else -1.0  # slack sign: >= rows +s, <= rows -s
            put(rk, np.broadcast_to(s_col[:, None], rk.shape), sgn)
            base = np.full(rk.shape, {"depth": b.z_min, "speed": b.speed_max}[kind])
            if kind == "depth":
                l[rk], u[rk] = base, np.inf
            else:
                l[rk], u[rk] = -np.inf, base
            lin_bounds.append(LinBound(rk.copy(), "l" if kind == "depth" else "u", base,
                                       np.arange(row.o_d.start, row.o_d.stop)))
        rr += nrow
    put(r_sl + np.arange(ns * H), oS + np.arange(ns * H), 1.0)
    l[r_sl:r_sl + ns * H], u[r_sl:r_sl + ns * H] = 0.0, np.inf

    # CSC pattern and where each source's entries land
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    vals_a, tags_a = np.concatenate(vals), np.concatenate(tags)
    nnz = rows_a.size
    ids = np.arange(1, nnz + 1, dtype=float)
    Aid = sp.coo_matrix((ids, (rows_a, cols_a)), shape=(m, n)).tocsc()
    Aid.sort_indices()
    if Aid.nnz != nnz:
        raise AssertionError("duplicate entries in the QP constraint pattern")
    pos = np.empty(nnz, dtype=np.int64)
    pos[Aid.data.astype(np.int64) - 1] = np.arange(nnz)
    Ax = np.zeros(nnz)
    Ax[pos] = vals_a
    lin_entries = []
    for i, (src, sign) in enumerate(sources, start=1):
        lin_entries.append(LinEntries(pos[tags_a == i].reshape(H, -1), src, sign))
    dest_A, dest_B = lin_entries[tag_A - 1].dest, lin_entries[tag_B - 1].dest

    # units (scaling): variables and the rows that carry them
    xs, us = state_units(cfg.units, fx_px, fy_px), control_units(cfg.units)
    s_units = np.array([s.unit for s in soft])
    a_unit = cfg.units.accel_m_s2
    var_unit = np.concatenate([np.tile(xs, H + 1), np.tile(us, H), np.full(nW * H, a_unit), np.tile(s_units, H)])
    row_unit = np.ones(m)
    row_unit[r_x0:r_x0 + NX] = xs
    row_unit[r_dyn:r_dyn + NX * H] = np.tile(xs, H)
    row_unit[r_acc:r_acc + nW * H] = a_unit
    row_unit[r_u:r_u + NU * H] = np.tile(us, H)
    row_unit[r_th:r_th + H] = xs[IX_THETA]
    for spec in soft:
        row_unit[soft_rows[spec.kind].ravel()] = spec.unit
    row_unit[r_sl:r_sl + ns * H] = np.tile(s_units, H)

    # image states held constant (identity rows, no input or coupling): over the whole horizon for
    # a method that does not use them, per stage where the target is (nearly) behind the camera
    a_img = np.isin(lin.A_rows, (IX_UI, IX_VI))
    a_vals = np.where(lin.A_rows == lin.A_cols, 1.0, 0.0)[a_img]
    b_img = np.isin(lin.B_rows, (IX_UI, IX_VI))
    decouple = (dest_A[:, a_img], a_vals, dest_B[:, b_img])

    return QPLayout(
        H=H, nz=n, m=m, oX=oX, oU=oU, oW=oW, oS=oS, soft=soft,
        r_x0=r_x0, r_dyn=r_dyn, r_acc=r_acc, r_u=r_u, r_th=r_th, r_soft=r_soft, r_sl=r_sl,
        A_indices=Aid.indices.copy(), A_indptr=Aid.indptr.copy(), Ax=Ax, l=l, u=u,
        u_lo=u_lo, u_hi=u_hi, var_unit=var_unit, row_unit=row_unit,
        dest_A=dest_A, dest_B=dest_B, lin_entries=lin_entries, lin_bounds=lin_bounds,
        soft_rows=soft_rows, image_decoupling=decouple, zblocks=zb, rblocks=rb,
    )
