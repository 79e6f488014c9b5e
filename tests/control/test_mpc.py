"""The RTI MPC: constraints, soft constraints, warm start, fallbacks, fixed sparsity, QP assembly."""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from common.config import GRAVITY_MPS2
from common.model import IX_THETA, IX_UI, IX_VI, NX, consistent_image_state, target_in_camera_np
from common.rotations import quat_from_axis_angle, quat_mul, quat_normalize
from uav_agent.control.bench import model_closed_loop
from uav_agent.control.config import MPCConfig, load_mpc_config
from uav_agent.control.mpc import (
    STATUS_FALLBACK_HOVER,
    STATUS_FALLBACK_SHIFT,
    STATUS_OK,
    MPCSolver,
)

TOL = 2e-3  # OSQP eps_abs 1e-3 on scaled rows


def hover_ref(H, p=(1.0, 0.0, 2.0)):
    x_ref = np.zeros((H + 1, 13))
    x_ref[:, 0:3] = p
    x_ref[:, 6] = 1.0
    return x_ref


def random_state(rng, params):
    """A state with the target in front of the camera (depth >= 0.5 m), anywhere in or near the image."""
    while True:
        x = np.zeros(NX)
        x[0:3] = rng.uniform([-2.0, -2.0, 1.0], [2.0, 2.0, 3.5])
        x[3:6] = rng.normal(0.0, 1.0, 3)
        tilt = quat_from_axis_angle(np.array([*rng.normal(size=2), 0.0]), rng.uniform(0, 0.3))
        yaw = quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi))
        x[6:10] = quat_normalize(quat_mul(yaw, tilt))
        x[IX_THETA] = rng.uniform(-1.0, 1.0)
        if target_in_camera_np(x, params)[2] >= 0.5:
            return consistent_image_state(x, params)


@pytest.fixture(scope="module")
def copa(copa_cfg, vehicle):
    return MPCSolver(copa_cfg, vehicle)


def test_hard_constraints_hold_on_random_states(copa, params):
    rng = np.random.default_rng(3)
    b = copa.bounds
    H = copa.H
    for _ in range(8):
        copa.reset()
        x0 = random_state(rng, params)
        psi = np.tile(np.concatenate([rng.normal(0, 1.0, 3) * [1, 1, 0], [0, 0, rng.uniform(-0.5, 0.5)]]), (H, 1))
        sol = copa.solve(x0, hover_ref(H, rng.uniform(-1.5, 1.5, 3) + [0, 0, 2.0]), psi)
        assert sol.status == STATUS_OK, sol.osqp_status
        u = sol.u
        assert np.all(u[:, 0] >= b.thrust_min - TOL) and np.all(u[:, 0] <= b.thrust_max + TOL)
        assert np.all(np.abs(u[:, 1:4]) <= b.rate_max + TOL)
        assert np.all(np.abs(u[:, 4]) <= b.theta_dot_max + TOL)
        # the angle bound holds exactly: the extracted plan re-integrates theta with rates limited
        # to the range (OSQP alone meets the state row only to ~0.05 rad, see _project_gimbal)
        th_tol = 1e-9
        assert np.all(sol.x[1:, IX_THETA] >= b.theta_min - th_tol) and np.all(sol.x[1:, IX_THETA] <= b.theta_max + th_tol)
        assert np.allclose(sol.x[0], x0, atol=TOL * np.maximum(1.0, np.abs(x0)))


def test_soft_fov_constraint_active_when_hard_one_is_infeasible(copa, params):
    # target far outside the image at x0: |u_I| <= 320 px cannot hold at step 1
    x0 = np.zeros(NX)
    x0[0:3] = [0.0, 3.0, 0.5]  # 3 m to the side, 0.5 m up: u_I ~ fx * 3 / 0.5 ~ 1600 px
    x0[6] = 1.0
    x0 = consistent_image_state(x0, params)
    assert abs(x0[IX_UI]) > 1500
    H = copa.H
    copa.reset()
    sol = copa.solve(x0, hover_ref(H, (0.0, 3.0, 0.5)), np.zeros((H, 6)))
    assert sol.status == STATUS_OK, sol.osqp_status
    j = copa.soft_kinds.index("u")
    # the hard bound is violated at stage 1 and the stage-1 slack absorbs it (px)
    assert abs(sol.x[1, IX_UI]) > copa.bounds.u_max + 5.0
    assert sol.slacks[0, j] >= abs(sol.x[1, IX_UI]) - 1.01 * copa.bounds.u_max
    # the slack is exact: planned |u_I| minus its slack stays within the bound
    assert np.all(np.abs(sol.x[1:, IX_UI]) - sol.slacks[:, j] <= 1.01 * copa.bounds.u_max)
    # and the violation shrinks along the horizon (the plan brings the target back)
    assert abs(sol.x[-1, IX_UI]) < abs(sol.x[1, IX_UI])


def test_warm_start_reduces_osqp_iterations(vehicle):
    cfg = load_mpc_config("copa")
    ctl, _ = model_closed_loop("copa", 60, cfg=cfg, vehicle=vehicle)
    problems = ctl.problems[10:60]
    cold_cfg = cfg.model_copy(update={"init_iterations": 1})
    warm, cold = MPCSolver(cfg, vehicle), MPCSolver(cold_cfg, vehicle)
    warm.solve(*problems[0][:3])
    it_w, it_c = [], []
    for x0, x_ref, psi, el in problems[1:]:
        it_w.append(warm.solve(x0, x_ref, psi, elapsed_s=el).iterations)
        cold.reset()
        it_c.append(cold.solve(x0, x_ref, psi).iterations)
    assert np.mean(it_w) < 0.5 * np.mean(it_c), (np.mean(it_w), np.mean(it_c))


def test_qp_failure_falls_back_to_shift_then_hover(vehicle):
    cfg = load_mpc_config("copa").model_copy(update={"max_shift_fallbacks": 2})
    s = MPCSolver(cfg, vehicle)
    ctl, _ = model_closed_loop("copa", 5, cfg=cfg, vehicle=vehicle)
    x0, x_ref, psi, _ = ctl.problems[-1]
    assert s.solve(x0, x_ref, psi).status == STATUS_OK
    good = s.solve(x0, x_ref, psi, elapsed_s=0.01)
    assert good.status == STATUS_OK
    s._osqp.update_settings(max_iter=1, eps_abs=1e-12, eps_rel=1e-12)
    first = s.solve(x0, x_ref, psi, elapsed_s=0.1)
    assert first.status == STATUS_FALLBACK_SHIFT
    assert np.allclose(first.u[0], good.u[1])  # the previous plan, one stage on
    assert s.solve(x0, x_ref, psi, elapsed_s=0.1).status == STATUS_FALLBACK_SHIFT
    hover = s.solve(x0, x_ref, psi, elapsed_s=0.1)
    assert hover.status == STATUS_FALLBACK_HOVER
    assert np.allclose(hover.u[0], s.hover_command(x0))
    # recovery: a working QP again gives 'ok' (cold start)
    s._osqp.update_settings(max_iter=cfg.osqp.max_iter, eps_abs=cfg.osqp.eps_abs, eps_rel=cfg.osqp.eps_rel)
    assert s.solve(x0, x_ref, psi).status == STATUS_OK


def test_non_finite_input_falls_back(copa, params):
    H = copa.H
    x0 = consistent_image_state(np.array([1.0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    copa.reset()
    assert copa.solve(x0, hover_ref(H), np.zeros((H, 6))).status == STATUS_OK
    bad = x0.copy()
    bad[3] = np.nan
    sol = copa.solve(bad, hover_ref(H), np.zeros((H, 6)))
    assert sol.status == STATUS_FALLBACK_SHIFT and np.all(np.isfinite(sol.u))
    copa.reset()
    sol = copa.solve(bad, hover_ref(H), np.zeros((H, 6)))
    assert sol.status == STATUS_FALLBACK_HOVER and np.all(np.isfinite(sol.u))


def test_sparsity_fixed_and_values_match_the_model_jacobians(copa, model, params):
    """The per-step value arrays, put back into the fixed pattern and unscaled, are exactly the
    QP the docstring states: x0 rows, X_{k+1} - A_k X_k - B_k U_k = c_k with F_jac's A_k, B_k."""
    H = copa.H
    pattern = copa.A_pattern, copa.P_pattern
    nnz = copa._Axs.size
    rng = np.random.default_rng(5)
    for _ in range(3):
        x0 = random_state(rng, params)
        copa.reset()
        copa.solve(x0, hover_ref(H), np.zeros((H, 6)))
        sol = copa.solve(x0, hover_ref(H), np.zeros((H, 6)), elapsed_s=0.01)
    assert copa._Axs.size == nnz
    for a, b in zip(pattern[0] + pattern[1], copa.A_pattern + copa.P_pattern):
        assert np.array_equal(a, b)
    # rebuild the last QP's A (unscaled) and check the dynamics blocks of two stages
    z_lin = copa._shifted(copa._z_prev, 0, 0.1)
    z_lin[:NX] = x0
    psi = rng.normal(0, 0.3, (H, 6))
    assert copa._linearize(z_lin, x0, psi)
    A = sp.csc_matrix((copa._Axs, copa._A_indices, copa._A_indptr), shape=(copa.m, copa.nz)).toarray()
    A = A / copa._E[:, None] / copa._D[None, :]
    X = z_lin[copa.oX:copa.oU].reshape(H + 1, NX)
    U = z_lin[copa.oU:copa.oS].reshape(H, 5)
    l = copa._l_step / copa._E
    for k in (0, H - 1):
        xk = x0 if k == 0 else X[k]
        xn, Ak, Bk = (np.asarray(v) for v in model.F_jac(xk, U[k], psi[k]))
        rows = slice(copa.r_dyn + NX * k, copa.r_dyn + NX * (k + 1))
        assert np.allclose(A[rows, copa.oX + NX * k: copa.oX + NX * (k + 1)], -Ak, atol=1e-8)
        assert np.allclose(A[rows, copa.oU + 5 * k: copa.oU + 5 * (k + 1)], -Bk, atol=1e-8)
        assert np.allclose(A[rows, copa.oX + NX * (k + 1): copa.oX + NX * (k + 2)], np.eye(NX))
        assert np.allclose(l[rows], xn.ravel() - Ak @ xk - Bk @ U[k], atol=1e-6)


def test_set_weights_changes_values_not_structure(copa_cfg, vehicle):
    s = MPCSolver(copa_cfg, vehicle)
    before = s.P_pattern
    cfg2 = copa_cfg.model_copy(update={"terminal_scale": 2.0})
    s.set_weights(cfg2)
    assert all(np.array_equal(a, b) for a, b in zip(before, s.P_pattern))
    with pytest.raises(ValueError):
        s.set_weights(copa_cfg.model_copy(update={"fov_constraint": False}))


def test_configs_load_and_reject_unknown_fields():
    from common.config import ConfigError, parse_config

    for m in ("copa", "coni", "coni-poi", "coni-pid"):
        cfg = load_mpc_config(m)
        assert cfg.method == m and cfg.horizon == 20 and cfg.dt_s == pytest.approx(0.1)
    with pytest.raises(ConfigError, match="Q.positon"):
        parse_config({"Q": {"positon": [1, 1, 1]}}, MPCConfig)
    with pytest.raises(ConfigError, match="fov_constraint"):
        parse_config({"gimbal": "fixed", "fov_constraint": True}, MPCConfig)


def test_hover_fallback_levels_the_uav(copa):
    """The hover fallback rotates body z towards N's z (zero rates would hold the tilt and fly the
    UAV away sideways, sinking) and holds altitude; level, it is the plain hover command."""
    from common.rotations import quat_to_rot

    x = np.zeros(NX)
    x[6] = 1.0
    assert np.allclose(copa.hover_command(x), [GRAVITY_MPS2, 0, 0, 0, 0])
    rng = np.random.default_rng(5)
    for _ in range(20):
        tilt = rng.uniform(0.05, 0.6)
        q = quat_mul(quat_from_axis_angle(np.array([0.0, 0.0, 1.0]), rng.uniform(-np.pi, np.pi)),
                     quat_from_axis_angle(np.array([*rng.normal(size=2), 0.0]), tilt))
        x[6:10] = q
        u = copa.hover_command(x)
        R = quat_to_rot(q)
        w = u[1:4]
        dR = R @ np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        assert dR[2, 2] > 0.0  # cos(tilt) = R[2, 2] increases: the UAV levels
        assert np.all(np.abs(w) <= copa.bounds.rate_max + 1e-12) and w[2] == 0.0 and u[4] == 0.0
        assert u[0] == pytest.approx(min(GRAVITY_MPS2 / R[2, 2], copa.bounds.thrust_max))
    x[6:10] = np.nan
    assert np.allclose(copa.hover_command(x), [GRAVITY_MPS2, 0, 0, 0, 0])


def test_quaternion_sign_flip_of_x0_does_not_change_the_step(vehicle):
    """q and -q are the same attitude: a measurement that crosses the hemisphere (at a relative
    yaw near 180 deg) must give the same command and warm start as the unflipped one, instead of
    an x0 inconsistent with the whole warm-started plan (which used to stall OSQP)."""
    cfg = load_mpc_config("copa")
    ctl, _ = model_closed_loop("copa", 30, cfg=cfg, vehicle=vehicle)
    problems = ctl.problems
    a, b = MPCSolver(cfg, vehicle), MPCSolver(cfg, vehicle)
    for x0, x_ref, psi, el in problems[:-1]:
        a.solve(x0, x_ref, psi, elapsed_s=el)
        b.solve(x0, x_ref, psi, elapsed_s=el)
    x0, x_ref, psi, el = problems[-1]
    flipped = x0.copy()
    flipped[6:10] *= -1.0
    sa = a.solve(x0, x_ref, psi, elapsed_s=el)
    sb = b.solve(flipped, x_ref, psi, elapsed_s=el)
    assert sa.status == sb.status == STATUS_OK
    assert sb.iterations == sa.iterations
    assert np.allclose(sb.u, sa.u, atol=1e-9)


def test_solver_without_soft_constraints_builds_and_solves(vehicle, params):
    """CoNi with no FOV/depth/tilt rows (no slack variables at all) is a valid QP."""
    cfg = load_mpc_config("coni").model_copy(update={"tilt_constraint": False})
    s = MPCSolver(cfg, vehicle)
    assert s.ns == 0
    H = s.H
    x0 = consistent_image_state(np.array([0.5, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0]), params)
    sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)))
    assert sol.status == STATUS_OK and sol.slacks.size == 0
