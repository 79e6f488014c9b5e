"""The RTI MPC: hard and soft constraints, the envelope, the height floor, the time limit, statuses,
warm start, fallbacks, fixed sparsity, QP assembly."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.sparse as sp

from common.config import GRAVITY_M_S2
from common.interfaces import Observation, UGVMotion
from common.model import (
    IX_THETA, IX_UI, NX, ActivePerceptionModel, consistent_image_state, target_in_camera_np,
    target_motion_from_primitives, ugv_speed_sequence,
)
from common.reference import CircleReference
from common.rotations import quat_from_axis_angle, quat_mul, quat_normalize, rot_z
from uav_agent.control.bench import model_closed_loop
from uav_agent.control.codegen import facet_normals
from uav_agent.control.config import MPCConfig, load_mpc_config
from uav_agent.control.controllers import make_controller
from uav_agent.control.mpc import (
    STATUS_FALLBACK_HOVER,
    STATUS_FALLBACK_SHIFT,
    STATUS_OK,
    MPCSolver,
    MPCStatus,
)

TOL = 2e-3  # inputs: OSQP's tolerance in the inputs' units (~1e-3 * unit), and they are clipped
THETA_TOL_RAD = 1e-3  # the gimbal-angle bound in the QP's own solution, no post-processing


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


def world_velocity(X, w, v_ugv):
    """B's world velocity in N's axes (K, 3) of states X (K, 13), N's yaw rates w (K,) and the UGV
    speeds v_ugv (K,): common.model.inertial_velocity in numpy."""
    vw = X[:, 3:6].copy()
    vw[:, 0] += v_ugv - w * X[:, 1]
    vw[:, 1] += w * X[:, 0]
    return vw


def mean_world_acceleration(X, psi, v_ugv, dt):
    """(H, 3) B's world acceleration averaged over each step of a plan X (H+1, 13), in N's axes at
    the step's start (N yaws by w dt over the step)."""
    w = psi[:, 5]
    vk = world_velocity(X[:-1], w, v_ugv[:-1])
    vn = world_velocity(X[1:], w, v_ugv[1:])
    return np.stack([(rot_z(w[k] * dt) @ vn[k] - vk[k]) / dt for k in range(w.size)])


@pytest.fixture(scope="module")
def copa(copa_cfg, vehicle):
    return MPCSolver(copa_cfg, vehicle)


def test_hard_constraints_hold_in_the_qp_solution(copa, params):
    """Inputs, gimbal angle and x0 as the QP returns them (the plan is not re-integrated): the
    scaling makes OSQP's tolerance 1e-4 rad in the gimbal-angle rows."""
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
        th = sol.x[1:, IX_THETA]
        assert np.all(th >= b.theta_min - THETA_TOL_RAD) and np.all(th <= b.theta_max + THETA_TOL_RAD)
        assert np.allclose(sol.x[0], x0, atol=TOL * np.maximum(1.0, np.abs(x0)))


def test_gimbal_angle_bound_is_active_and_met_to_1e3_rad(copa, params):
    """Target almost level ahead: centring it would need the camera beyond its 83 deg end stop; the
    QP's own plan rides the bound to 1e-3 rad (no post-processing of theta)."""
    H = copa.H
    b = copa.bounds
    x0 = np.zeros(NX)
    x0[0:3] = [-4.0, 0.0, 0.1]  # the target 4 m ahead, 0.1 m below: 88.6 deg from straight down
    x0[6] = 1.0
    x0[IX_THETA] = 1.35
    x0 = consistent_image_state(x0, params)
    copa.reset()
    for el in (None, 0.0, 0.0, 0.0, 0.0):
        sol = copa.solve(x0, hover_ref(H, (-4.0, 0.0, 0.1)), np.zeros((H, 6)), elapsed_s=el)
        assert sol.status == STATUS_OK, sol.osqp_status
    th = sol.x[1:, IX_THETA]
    assert th.max() > b.theta_max - 0.01  # the bound is active
    assert th.max() <= b.theta_max + THETA_TOL_RAD and th.min() >= b.theta_min - THETA_TOL_RAD


def test_soft_fov_constraint_active_when_hard_one_is_infeasible(copa, params):
    # target outside the image at x0, to the side (the pitch gimbal cannot help): |u_I| <= 320 px
    # would need ~0.3 rad of roll in the first 0.1 s, the body rate limit allows 0.1 rad
    x0 = np.zeros(NX)
    x0[0:3] = [0.0, 4.0, 1.5]  # 4 m to the side, 1.5 m up: u_I ~ fx * 4 / 1.5 ~ 640 px
    x0[6] = 1.0
    x0 = consistent_image_state(x0, params)
    assert abs(x0[IX_UI]) > 600
    H = copa.H
    copa.reset()
    sol = copa.solve(x0, hover_ref(H, (0.0, 4.0, 1.5)), np.zeros((H, 6)))
    assert sol.status == STATUS_OK, sol.osqp_status
    j = copa.soft_kinds.index("u")
    # the hard bound is violated at stage 1 and the stage-1 slack absorbs it (px)
    assert abs(sol.x[1, IX_UI]) > copa.bounds.u_max + 5.0
    assert sol.slacks[0, j] >= abs(sol.x[1, IX_UI]) - 1.01 * copa.bounds.u_max
    # the slack is exact: planned |u_I| minus its slack stays within the bound
    assert np.all(np.abs(sol.x[1:, IX_UI]) - sol.slacks[:, j] <= 1.01 * copa.bounds.u_max)
    # and the violation shrinks along the horizon (the plan brings the target back)
    assert abs(sol.x[-1, IX_UI]) < copa.bounds.u_max < abs(sol.x[1, IX_UI])


def test_the_fov_margin_moves_the_soft_image_bounds_inside_the_border(copa_cfg, vehicle):
    from uav_agent.control.limits import mpc_bounds

    cam = vehicle.camera
    for margin in (0.0, 80.0):
        b = mpc_bounds(copa_cfg.model_copy(update={"fov_margin_px": margin}), vehicle)
        assert (b.u_max, b.v_max) == (cam.u_max_px - margin, cam.v_max_px - margin)
    with pytest.raises(ValueError):
        MPCConfig.model_validate({**copa_cfg.model_dump(), "fov_margin_px": -1.0})


def _far_reference_plan(cfg, vehicle, params, x_ref_fn, v_ugv, iterations=6):
    s = MPCSolver(cfg, vehicle)
    H = s.H
    x0 = consistent_image_state(np.array([0.0, 0.0, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0]), params)
    psi = np.zeros((H, 6))
    x_ref = x_ref_fn(H)
    sol = s.solve(x0, x_ref, psi, ugv_speed=v_ugv)
    for _ in range(iterations):  # SQP iterations on the same problem
        sol = s.solve(x0, x_ref, psi, elapsed_s=0.0, ugv_speed=v_ugv)
    assert sol.status == STATUS_OK, sol.osqp_status
    return s, sol, psi


def test_envelope_rows_are_active_and_bound_the_world_acceleration(load_untimed, vehicle, params):
    """A reference 8 m away asks for far more than 3 m/s^2: with the envelope the plan's world
    acceleration (mean over each step, N's rotation included) stays in the octagon around 3 m/s^2
    and the vertical bound; without it the same plan accelerates far harder."""
    cfg = load_untimed("copa")
    a_max = vehicle.quadrotor.accel_max_m_s2

    def far(H):
        return hover_ref(H, (8.0, 0.0, 2.0))

    v_ugv = np.zeros(cfg.horizon + 1)
    s, sol, psi = _far_reference_plan(cfg, vehicle, params, far, v_ugv)
    a = mean_world_acceleration(sol.x, psi, v_ugv, s.dt)
    proj = a[:, :2] @ facet_normals().T  # (H, 8) the rows' values
    jh, jv = s.soft_kinds.index("accel_h"), s.soft_kinds.index("accel_v")
    tol = 0.02  # m/s^2: OSQP's tolerance in the rows' 3 m/s^2 unit
    assert np.all(proj <= a_max + sol.slacks[:, jh:jh + 1] + tol)
    assert np.all(np.abs(a[:, 2]) <= s.bounds.accel_v_max + sol.slacks[:, jv] + tol)
    assert proj.max() > a_max - 0.05  # active: the plan uses the envelope it has
    # exact penalty: the catch-up is mostly within the envelope (slack only where tracking pays
    # more than the L1 weight), and the horizontal never exceeds the octagon's corner by much
    assert np.linalg.norm(a[:, :2], axis=1).max() <= a_max / math.cos(math.pi / 8) + sol.slacks[:, jh].max() + tol
    _, free, _ = _far_reference_plan(cfg.model_copy(update={"envelope_constraint": False}), vehicle, params, far, v_ugv,
                                     iterations=0)
    a_free = mean_world_acceleration(free.x, psi, v_ugv, s.dt)
    assert np.linalg.norm(a_free[:, :2], axis=1).max() > 2.0 * a_max


def test_envelope_rows_bound_the_world_speed(load_untimed, vehicle, params):
    """The UGV at 10 m/s and a reference racing ahead at 6 m/s relative ask for 16 m/s in the
    world: the plan's world speed ([v_x, 0, 0] + Omega x p + v) stays at 12 m/s."""
    cfg = load_untimed("copa")
    v_max = vehicle.quadrotor.speed_max_m_s
    H = cfg.horizon
    t = np.arange(H + 1) * cfg.dt_s

    def racing(H):
        x_ref = hover_ref(H)
        x_ref[:, 0] = 6.0 * t
        x_ref[:, 3] = 6.0
        return x_ref

    v_ugv = np.full(H + 1, 10.0)
    s, sol, psi = _far_reference_plan(cfg, vehicle, params, racing, v_ugv)
    w = np.concatenate([psi[:, 5], psi[-1:, 5]])
    speed = np.linalg.norm(world_velocity(sol.x, w, v_ugv), axis=1)
    j = s.soft_kinds.index("speed")
    assert np.all(speed[1:] <= v_max + sol.slacks[:, j] + 0.05)
    assert speed.max() > v_max - 0.1
    _, free, _ = _far_reference_plan(cfg.model_copy(update={"envelope_constraint": False}), vehicle, params,
                                     racing, v_ugv, iterations=0)
    assert np.linalg.norm(world_velocity(free.x, w, v_ugv), axis=1).max() > v_max + 0.5


def _fall_behind(cfg, vehicle, params, seconds=7.0):
    """Pure-model closed loop (the RK4 model as plant, 100 Hz): the UAV starts 4 m behind its
    reference, 0.7 m low and sinking at 1.5 m/s while the UGV accelerates at 3 m/s^2 and turns at
    its grip limit. Returns (min height, max horizontal distance, final height)."""
    ref = CircleReference(radius_m=1.0, rate_rad_s=0.5, height_m=2.0)
    ctl = make_controller("copa", ref, vehicle, cfg=cfg)
    plant = ActivePerceptionModel(params, 0.01)
    x = np.zeros(NX)
    x[0:3] = ref.sample(0.0)[0][0] + [-4.0, 0.0, -0.7]
    x[3:6] = [-3.0, 0.0, -1.5]
    x[6] = 1.0
    x = consistent_image_state(x, params)
    v_x, dt = 3.8, 0.01
    z, d = [], []
    for i in range(int(seconds / dt)):
        t = i * dt
        a_x = 3.0 if v_x < 9.5 else 0.0
        w = -min(0.8, 3.0 / v_x)
        cmd = ctl.step(Observation(t, x.copy(), True, (UGVMotion(t, v_x, a_x, w),)))
        u = np.array([cmd.thrust_m_s2, *cmd.omega_B, cmd.gimbal_rate])
        x = np.asarray(plant.F(x, u, target_motion_from_primitives(v_x, a_x, w))).ravel()
        v_x += dt * a_x
        z.append(x[2])
        d.append(math.hypot(x[0], x[1]))
    return min(z), max(d), z[-1]


def test_height_floor_holds_when_falling_behind(load_untimed, vehicle, params):
    """Height has priority: the UAV gives up distance, not height (floor 1 m); the old limits
    (thrust capped at g + 3 m/s^2, no height rows, no envelope) sink to ~0.57 m, 0.43 m under the
    floor (with copa.yaml's weights; 1.7 m lost with the image weight 1e-3 it had before)."""
    cfg = load_untimed("copa")
    z_min, d_max, z_end = _fall_behind(cfg, vehicle, params)
    assert z_min >= cfg.height_floor_m - 0.05
    assert d_max > 3.5  # it did fall behind (and was not pulled down to catch up)
    assert abs(z_end - 2.0) < 0.1
    old = cfg.model_copy(update={"height_constraint": False, "envelope_constraint": False,
                                 "thrust_max_m_s2": GRAVITY_M_S2 + vehicle.quadrotor.accel_max_m_s2})
    z_old, _, _ = _fall_behind(old, vehicle, params)
    assert z_old < cfg.height_floor_m - 0.3


def test_statuses_are_an_enum_with_the_string_values(copa, params):
    assert [s.value for s in MPCStatus] == ["ok", "fallback_shift", "fallback_hover"]
    H = copa.H
    copa.reset()
    x0 = consistent_image_state(np.array([1.0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    sol = copa.solve(x0, hover_ref(H), np.zeros((H, 6)))
    assert isinstance(sol.status, MPCStatus) and sol.status is MPCStatus.OK
    assert sol.status == "ok" and f"{sol.status}" == "ok" and {sol.status: 1} == {"ok": 1}


def test_time_limit_is_the_budget_left_after_the_linearization(copa_cfg, vehicle, params):
    cfg = copa_cfg.model_copy(update={"step_budget_ms": 6.0})
    s = MPCSolver(cfg, vehicle)
    H = s.H
    x0 = consistent_image_state(np.array([1.0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    s.solve(x0, hover_ref(H), np.zeros((H, 6)))
    sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)), elapsed_s=0.01)
    limit_ms = 1e3 * s.qp.time_limit_s
    # what the step had used before its QP lies between the linearization and the whole step
    assert cfg.step_budget_ms - sol.timing_ms["total"] <= limit_ms <= cfg.step_budget_ms - sol.timing_ms["linearize"] + 0.05
    assert 0.0 < limit_ms < cfg.step_budget_ms


def test_time_limit_stops_osqp_and_the_step_falls_back(copa_cfg, vehicle, params):
    """A budget far below one QP: OSQP stops at its time limit (long before its iteration cap, on
    a cold start too) and the step is answered by the fallback, not by the unfinished iterate."""
    cfg = copa_cfg.model_copy(update={"step_budget_ms": 0.02})
    s = MPCSolver(cfg, vehicle)
    H = s.H
    x0 = consistent_image_state(np.array([1.5, -1.0, 2.5, 1.0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)))  # cold: up to cold_max_iter per SQP iteration
    assert sol.osqp_status == "run time limit reached"
    assert sol.iterations < cfg.cold_max_iter
    assert sol.status == STATUS_FALLBACK_HOVER  # no plan yet: hover
    assert np.all(np.isfinite(sol.u))


def test_a_cold_start_has_its_own_budget(copa_cfg, vehicle, params):
    """The first state (or one after a hover) is solved within cold_step_budget_ms, the steps after
    it within step_budget_ms: a budget no cold start fits never gives a plan otherwise."""
    x0 = consistent_image_state(np.array([1.5, -1.0, 2.5, 1.0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    tight = copa_cfg.model_copy(update={"step_budget_ms": 0.02, "cold_resume_steps": 0})
    for cold_budget_ms, first in ((None, STATUS_FALLBACK_HOVER), (1000.0, STATUS_OK)):
        s = MPCSolver(tight.model_copy(update={"cold_step_budget_ms": cold_budget_ms}), vehicle)
        H = s.H
        sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)))
        assert sol.status == first, (cold_budget_ms, sol.osqp_status)
        assert 1e3 * s.qp.time_limit_s <= (cold_budget_ms or tight.step_budget_ms)
    sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)), elapsed_s=0.01)  # warm: the tight budget again
    assert sol.osqp_status == "run time limit reached" and sol.status == STATUS_FALLBACK_SHIFT
    assert 1e3 * s.qp.time_limit_s <= tight.step_budget_ms


def test_a_cold_start_stopped_by_the_time_limit_is_continued_by_the_next(copa_cfg, vehicle, params):
    """A cold start whose QP the time limit stopped falls back to a hover, and the next step's cold
    start goes on from OSQP's iterate rather than from scratch (here the stop is simulated on a
    finished QP, so that iteration counts, not the machine's speed, show it)."""
    from uav_agent.control.osqp_qp import TIME_LIMITED

    x0 = consistent_image_state(np.array([1.5, -1.0, 2.5, 1.0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    iterations = {}
    for resume_steps in (0, 5):
        s = MPCSolver(copa_cfg.model_copy(update={"cold_resume_steps": resume_steps, "init_iterations": 1}), vehicle)
        H = s.H
        stop_next = [True]

        def stopped(r):
            if stop_next[0]:
                stop_next[0] = False
                return dataclasses.replace(r, status=TIME_LIMITED, status_text="run time limit reached")
            return r

        s.qp.set_result_filter(stopped)
        sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)))
        assert sol.status == STATUS_FALLBACK_HOVER  # an unfinished iterate is never flown
        sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)), elapsed_s=0.01)
        assert sol.status == STATUS_OK
        iterations[resume_steps] = sol.iterations
    assert iterations[5] <= iterations[0] / 4, iterations  # from the iterate: a few checks; from scratch: ~200


def test_warm_start_reduces_osqp_iterations(load_untimed, vehicle):
    cfg = load_untimed("copa")
    ctl, _ = model_closed_loop("copa", 60, cfg=cfg, vehicle=vehicle)
    problems = ctl.problems[10:60]
    cold_cfg = cfg.model_copy(update={"init_iterations": 1})
    warm, cold = MPCSolver(cfg, vehicle), MPCSolver(cold_cfg, vehicle)
    warm.solve(*problems[0][:3], ugv_speed=problems[0].ugv_speed)
    it_w, it_c = [], []
    for x0, x_ref, psi, el, v_ugv in problems[1:]:
        it_w.append(warm.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv).iterations)
        cold.reset()
        it_c.append(cold.solve(x0, x_ref, psi, ugv_speed=v_ugv).iterations)
    assert np.mean(it_w) < 0.5 * np.mean(it_c), (np.mean(it_w), np.mean(it_c))


def test_qp_failure_falls_back_to_shift_then_hover(load_untimed, vehicle):
    cfg = load_untimed("copa").model_copy(update={"max_shift_fallbacks": 2})
    s = MPCSolver(cfg, vehicle)
    ctl, _ = model_closed_loop("copa", 5, cfg=cfg, vehicle=vehicle)
    x0, x_ref, psi, _, v_ugv = ctl.problems[-1]
    assert s.solve(x0, x_ref, psi, ugv_speed=v_ugv).status == STATUS_OK
    good = s.solve(x0, x_ref, psi, elapsed_s=0.01, ugv_speed=v_ugv)
    assert good.status == STATUS_OK
    s.qp.set_limits(1, 1e-12, 0.0)  # OSQP cannot converge: every QP now fails
    first = s.solve(x0, x_ref, psi, elapsed_s=0.1, ugv_speed=v_ugv)
    assert first.status == STATUS_FALLBACK_SHIFT and first.osqp_status == "maximum iterations reached"
    assert np.allclose(first.u[0], good.u[1])  # the previous plan, one stage on
    second = s.solve(x0, x_ref, psi, elapsed_s=0.1, ugv_speed=v_ugv)
    assert second.status == STATUS_FALLBACK_SHIFT
    assert np.allclose(second.u[0], good.u[2])
    hover = s.solve(x0, x_ref, psi, elapsed_s=0.1, ugv_speed=v_ugv)
    assert hover.status == STATUS_FALLBACK_HOVER
    assert np.allclose(hover.u[0], s.hover_command(x0))
    # recovery: a working QP again gives 'ok' (cold start)
    s.qp.set_limits(cfg.osqp.max_iter, cfg.osqp.eps_abs, cfg.osqp.eps_rel)
    assert s.solve(x0, x_ref, psi, ugv_speed=v_ugv).status == STATUS_OK


def test_non_finite_input_falls_back(copa, params):
    H = copa.H
    x0 = consistent_image_state(np.array([1.0, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.3]), params)
    copa.reset()
    assert copa.solve(x0, hover_ref(H), np.zeros((H, 6))).status == STATUS_OK
    bad = x0.copy()
    bad[3] = np.nan
    sol = copa.solve(bad, hover_ref(H), np.zeros((H, 6)))
    assert sol.status == STATUS_FALLBACK_SHIFT and np.all(np.isfinite(sol.u))
    speed = np.full(H + 1, np.inf)
    assert copa.solve(x0, hover_ref(H), np.zeros((H, 6)), ugv_speed=speed).status == STATUS_FALLBACK_SHIFT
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
        copa.solve(x0, hover_ref(H), np.zeros((H, 6)), elapsed_s=0.01)
    assert copa._Axs.size == nnz
    for a, b in zip(pattern[0] + pattern[1], copa.A_pattern + copa.P_pattern):
        assert np.array_equal(a, b)
    # rebuild the last QP's A (unscaled) and check the dynamics blocks of two stages
    z_lin = copa._shifted(copa._z_prev, 0, 0.1)
    z_lin[:NX] = x0
    psi = rng.normal(0, 0.3, (H, 6)) * [1, 1, 0, 0, 0, 1]  # a_N = [a_x, a_y, 0], Omega_N = [0, 0, w]
    v_ugv = ugv_speed_sequence(2.0, psi[:, 0], copa.dt)
    assert copa._linearize(z_lin, x0, psi, v_ugv)
    L = copa.layout
    A = sp.csc_matrix((copa._Axs, L.A_indices, L.A_indptr), shape=(copa.m, copa.nz)).toarray()
    A = A / copa._E[:, None] / copa._D[None, :]
    X = z_lin[copa.oX:copa.oU].reshape(H + 1, NX)
    U = z_lin[copa.oU:copa.oW].reshape(H, 5)
    lo = copa._l_s / copa._E
    for k in (0, H - 1):
        xk = x0 if k == 0 else X[k]
        xn, Ak, Bk = (np.asarray(v) for v in model.F_jac(xk, U[k], psi[k]))
        rows = slice(L.r_dyn + NX * k, L.r_dyn + NX * (k + 1))
        assert np.allclose(A[rows, copa.oX + NX * k: copa.oX + NX * (k + 1)], -Ak, atol=1e-8)
        assert np.allclose(A[rows, copa.oU + 5 * k: copa.oU + 5 * (k + 1)], -Bk, atol=1e-8)
        assert np.allclose(A[rows, copa.oX + NX * (k + 1): copa.oX + NX * (k + 2)], np.eye(NX))
        assert np.allclose(lo[rows], xn.ravel() - Ak @ xk - Bk @ U[k], atol=1e-6)
    # the auxiliary acceleration rows: W_k = B's world acceleration averaged over step k (linear
    # in the states, so the linearization is exact)
    k = 3
    rows = L.r_acc + 2 * k + np.arange(2)
    Xp = X.copy()
    Xp[0] = x0
    a = mean_world_acceleration(Xp, psi, v_ugv, copa.dt)[k]
    assert np.allclose(A[rows][:, copa.oW + 2 * k:copa.oW + 2 * (k + 1)], np.eye(2))
    lin_part = -A[rows][:, copa.oX + NX * k:copa.oX + NX * (k + 2)] @ np.concatenate([Xp[k], Xp[k + 1]])
    assert np.allclose(lin_part + lo[rows], a[:2], atol=1e-6)
    # the octagon's rows act on W_k with the facet normals
    rows_h = L.soft_rows["accel_h"][k]
    assert np.allclose(A[rows_h][:, copa.oW + 2 * k:copa.oW + 2 * k + 2], facet_normals(), atol=1e-12)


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
        # the envelope and the height priority hold for every method
        assert cfg.envelope_constraint and cfg.height_constraint
        assert cfg.step_budget_ms is None  # trials: no wall-clock limit (deterministic whatever the load)
    from uav_agent.config import load_agent_config

    budget = load_agent_config().control.step_budget_ms  # the agent's: inside its 100 Hz control period
    assert budget is not None and 0.0 < budget < 1e3 * 0.01
    with pytest.raises(ConfigError, match="Q.positon"):
        parse_config({"Q": {"positon": [1, 1, 1]}}, MPCConfig)
    with pytest.raises(ConfigError, match="fov_constraint"):
        parse_config({"gimbal": "fixed", "fov_constraint": True}, MPCConfig)
    with pytest.raises(ConfigError, match="tilt_constraint"):  # replaced by the envelope rows
        parse_config({"tilt_constraint": True}, MPCConfig)


def test_thrust_box_is_the_airframes(copa, vehicle):
    """Hard thrust bounds: the airframe's thrust-to-weight above (holding height while tilted needs
    more than g + a_max), g - a_max below."""
    b = copa.bounds
    assert b.thrust_max == pytest.approx(vehicle.quadrotor.thrust_to_weight * GRAVITY_M_S2)
    assert b.thrust_min == pytest.approx(GRAVITY_M_S2 - vehicle.quadrotor.accel_max_m_s2)
    assert b.rate_max == vehicle.quadrotor.body_rate_max_rad_s


def test_hover_fallback_levels_the_uav(copa):
    """The hover fallback rotates body z towards N's z (zero rates would hold the tilt and fly the
    UAV away sideways, sinking) and holds altitude; level, it is the plain hover command."""
    from common.rotations import quat_to_rot

    x = np.zeros(NX)
    x[6] = 1.0
    assert np.allclose(copa.hover_command(x), [GRAVITY_M_S2, 0, 0, 0, 0])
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
        assert u[0] == pytest.approx(min(GRAVITY_M_S2 / R[2, 2], copa.bounds.thrust_max))
    x[6:10] = np.nan
    assert np.allclose(copa.hover_command(x), [GRAVITY_M_S2, 0, 0, 0, 0])


def test_quaternion_sign_flip_of_x0_does_not_change_the_step(load_untimed, vehicle):
    """q and -q are the same attitude: a measurement that crosses the hemisphere (at a relative
    yaw near 180 deg) must give the same command and warm start as the unflipped one, instead of
    an x0 inconsistent with the whole warm-started plan (which used to stall OSQP)."""
    cfg = load_untimed("copa")
    ctl, _ = model_closed_loop("copa", 30, cfg=cfg, vehicle=vehicle)
    problems = ctl.problems
    a, b = MPCSolver(cfg, vehicle), MPCSolver(cfg, vehicle)
    for x0, x_ref, psi, el, v_ugv in problems[:-1]:
        a.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
        b.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
    x0, x_ref, psi, el, v_ugv = problems[-1]
    flipped = x0.copy()
    flipped[6:10] *= -1.0
    sa = a.solve(x0, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
    sb = b.solve(flipped, x_ref, psi, elapsed_s=el, ugv_speed=v_ugv)
    assert sa.status == sb.status == STATUS_OK
    assert sb.iterations == sa.iterations
    assert np.allclose(sb.u, sa.u, atol=1e-9)


def test_solver_without_soft_constraints_builds_and_solves(load_untimed, vehicle, params):
    """CoNi with no envelope or height rows (no slack variables at all) is a valid QP."""
    cfg = load_untimed("coni").model_copy(update={"envelope_constraint": False, "height_constraint": False})
    s = MPCSolver(cfg, vehicle)
    assert s.ns == 0
    H = s.H
    x0 = consistent_image_state(np.array([0.5, 0, 2, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0]), params)
    sol = s.solve(x0, hover_ref(H), np.zeros((H, 6)))
    assert sol.status == STATUS_OK and sol.slacks.size == 0
