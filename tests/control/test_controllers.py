"""Controllers in a pure-model closed loop (common.model's RK4 as the plant), predictors, PID."""

import math

import numpy as np
import pytest

from common.interfaces import Command, Observation, UGVMotion
from common.model import IX_THETA, IX_UI, IX_VI, ActivePerceptionModel, consistent_image_state
from common.reference import CircleReference
from uav_agent.control.config import PIDGains, load_mpc_config
from uav_agent.control.controllers import GimbalPID, make_controller
from uav_agent.prediction import ZOHPredictor

REF = CircleReference(radius_m=1.5, rate_rad_s=0.5, height_m=2.0)


def closed_loop(method, vehicle, params, seconds, x0=None, ugv=(0.0, 0.0, 0.0)):
    # without the step budget: see conftest.py (a loaded machine must not decide the statuses)
    cfg = load_mpc_config(method).model_copy(update={"step_budget_ms": 1000.0})
    ctl = make_controller(method, REF, vehicle, cfg=cfg)
    plant = ActivePerceptionModel(params, 0.01)
    if x0 is None:
        x0 = np.array([0.5, -1.0, 1.5, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0])
    x = consistent_image_state(x0, params)
    v_x, a_x, w_z = ugv
    xs, cmds = [x], []
    for i in range(int(seconds / 0.01)):
        t = i * 0.01
        cmd = ctl.step(Observation(t, x.copy(), True, (UGVMotion(t, v_x, a_x, w_z),)))
        u = np.array([cmd.thrust_m_s2, *cmd.omega_B, cmd.gimbal_rate])
        psi = np.array([a_x, v_x * w_z, 0, 0, 0, w_z])
        x = np.asarray(plant.F(x, u, psi)).ravel()
        v_x += 0.01 * a_x
        xs.append(x)
        cmds.append(cmd)
    return ctl, np.array(xs), cmds


def test_copa_converges_to_circle_and_centres_target(vehicle, params):
    ctl, xs, cmds = closed_loop("copa", vehicle, params, 6.0)
    assert all(isinstance(c, Command) for c in cmds)
    assert all(c.status == "ok" for c in cmds[1:])
    t = np.arange(len(xs)) * 0.01
    p_ref, _ = REF.sample(t)
    err = np.linalg.norm(xs[:, :3] - p_ref, axis=1)
    late = t >= 4.0
    assert err[late].max() < 0.1
    assert np.abs(xs[late, IX_UI]).max() < 10.0 and np.abs(xs[late, IX_VI]).max() < 10.0
    # the gimbal does the work: the camera looks toward the circle's centre, not straight down
    assert np.abs(xs[late, IX_THETA]).mean() > 0.3
    info = cmds[-1].info
    assert set(info["timing_ms"]) == {"linearize", "qp", "extract", "total"}
    assert info["osqp_iter"] > 0


def test_coni_keeps_camera_fixed(vehicle, params):
    ctl, xs, cmds = closed_loop("coni", vehicle, params, 1.5, ugv=(2.0, 0.5, 0.3))
    assert all(c.gimbal_rate == 0.0 for c in cmds)
    assert np.all(xs[:, IX_THETA] == 0.0)
    sol = ctl.last_solution
    assert np.all(sol.x[:, IX_THETA] == 0.0) and np.all(sol.u[:, 4] == 0.0)
    t = np.arange(len(xs)) * 0.01
    assert np.linalg.norm(xs[-1, :3] - REF.sample(t[-1])[0][0]) < 0.5


def test_coni_pid_gimbal_tracks_v_I(vehicle, params):
    ctl, xs, cmds = closed_loop("coni-pid", vehicle, params, 4.0)
    assert any(c.gimbal_rate != 0.0 for c in cmds)
    assert np.abs(xs[-50:, IX_VI]).max() < 40.0  # the PID centres the pitch axis


def test_coni_poi_runs_with_fixed_camera(vehicle, params):
    ctl, xs, cmds = closed_loop("coni-poi", vehicle, params, 1.0)
    assert all(c.gimbal_rate == 0.0 for c in cmds) and all(c.status == "ok" for c in cmds[1:])


def test_not_visible_uses_pose_projection_and_clamps_theta(vehicle, params, load_untimed):
    # untimed: this cold start (camera at its end stop, the target 1340 px outside) needs ~1400
    # OSQP iterations; with the 6 ms budget it is answered by the hover fallback (tested apart)
    ctl = make_controller("copa", REF, vehicle, cfg=load_untimed("copa"))
    x = consistent_image_state(np.array([0.5, 0.2, 2.0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0.0]), params)
    stale = x.copy()
    stale[IX_UI], stale[IX_VI], stale[IX_THETA] = 999.0, -999.0, 3.0
    x0 = ctl.build_x0(Observation(0.0, stale, False, ()))
    assert x0[IX_THETA] == pytest.approx(vehicle.gimbal.angle_max)
    expect = consistent_image_state(np.concatenate([x[:12], [vehicle.gimbal.angle_max]]), params)
    assert x0[IX_UI] == pytest.approx(expect[IX_UI]) and x0[IX_VI] == pytest.approx(expect[IX_VI])
    cmd = ctl.step(Observation(0.0, stale, False, ()))
    assert cmd.status == "ok" and abs(cmd.gimbal_rate) <= vehicle.gimbal.rate_max + 1e-9


def test_unknown_method_is_rejected(vehicle):
    with pytest.raises(ValueError, match="unknown method"):
        make_controller("pampc", REF, vehicle)


def test_zoh_repeats_latest_sample():
    pred = ZOHPredictor(horizon=20, dt_s=0.1)
    hist = (UGVMotion(0.0, 1.0, 0.3, 0.1), UGVMotion(0.02, 2.0, 0.0, 0.4))
    psi = pred.predict(hist, 0.02)
    assert psi.shape == (20, 6)
    assert np.allclose(psi, [0.0, 2.0 * 0.4, 0.0, 0.0, 0.0, 0.4])
    # with a_x != 0 the held a_x propagates v_x: a_N,y = v_x(t_k) * omega_z
    hist = (UGVMotion(1.0, 2.0, 1.0, 0.5),)
    psi = pred.predict(hist, 1.0)
    assert np.allclose(psi[:, 0], 1.0) and np.allclose(psi[:, 5], 0.5)
    assert np.allclose(psi[:, 1], (2.0 + 0.1 * np.arange(20)) * 0.5)
    assert np.allclose(pred.predict((), 0.0), 0.0)


def test_gimbal_pid_sign_saturation_and_anti_windup():
    g = PIDGains(kp=4.0, ki=2.0, kd=0.0, integral_limit_rad_s=0.3, derivative_filter_s=0.05)
    pid = GimbalPID(g, fy_px=227.0, theta_min=-1.0, theta_max=1.0, rate_max=math.pi)
    assert pid.step(100.0, True, 0.0, 0.01) < 0.0  # target below centre: pitch so v_I falls
    assert pid.step(-100.0, True, 0.0, 0.01) > 0.0
    pid.reset()
    for _ in range(500):  # large error at the end stop: output held, integrator bounded
        r = pid.step(-2000.0, True, 1.0, 0.01)
    assert r == 0.0 and abs(pid.integral) <= 0.3 + 1e-12
    assert pid.step(50.0, False, 0.0, 0.01) == 0.0  # target lost: hold


def test_ipopt_reference_matches_converged_rti(vehicle, params):
    from uav_agent.control.ipopt_reference import IpoptMPC
    from uav_agent.control.mpc import MPCSolver

    cfg = load_mpc_config("copa").model_copy(update={"init_iterations": 8, "step_budget_ms": 1000.0})
    cfg = cfg.model_copy(update={"osqp": cfg.osqp.model_copy(update={"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 4000})})
    s = MPCSolver(cfg, vehicle)
    ip = IpoptMPC(s)
    x0 = consistent_image_state(np.array([1.2, -0.8, 2.2, 0.3, 0, 0, 1, 0, 0, 0, 0, 0, -0.2]), params)
    H = s.H
    x_ref = np.zeros((H + 1, 13))
    x_ref[:, 6] = 1.0
    x_ref[:, 0:3], x_ref[:, 3:6] = REF.sample(np.arange(H + 1) * 0.1)
    psi = np.tile([0.5, 0.2, 0, 0, 0, 0.2], (H, 1))
    sol = s.solve(x0, x_ref, psi)
    for _ in range(5):  # SQP iterations on the same problem (no shift)
        sol = s.solve(x0, x_ref, psi, elapsed_s=0.0)
    u_ip, x_ip, info = ip.solve(x0, x_ref, psi)
    assert info["success"], info
    assert np.allclose(sol.u[0], u_ip[0], atol=0.05), (sol.u[0], u_ip[0])
    assert np.allclose(sol.x[:, :3], x_ip[:, :3], atol=0.02)


def test_face_target_yaw_reference_points_body_x_at_the_ugv(vehicle):
    ctl = make_controller("coni-pid", REF, vehicle)
    assert ctl.cfg.yaw_reference == "face_target"
    x_ref = ctl.reference_horizon(3.0)
    p = x_ref[:, 0:3]
    from common.rotations import quat_to_rot

    for k in range(x_ref.shape[0]):
        x_B_in_N = quat_to_rot(x_ref[k, 6:10]) @ [1.0, 0.0, 0.0]
        to_ugv = -p[k, :2] / np.linalg.norm(p[k, :2])
        # the UGV lies on the body x axis, ahead or behind (the pitch gimbal looks both ways)
        assert abs(np.dot(x_B_in_N[:2], to_ugv)) == pytest.approx(1.0, abs=1e-9)
    # a free-yaw method keeps the level, yaw-0 reference
    assert np.allclose(make_controller("copa", REF, vehicle).reference_horizon(3.0)[:, 6:10], [1, 0, 0, 0])


def test_coni_pid_turns_to_face_the_target_and_centres_it(vehicle, params):
    # start facing away from the UGV: the pitch gimbal alone could not centre the target
    yaw0 = math.atan2(1.0, -0.5) + math.pi
    x0 = np.array([0.5, -1.0, 1.5, 0, 0, 0, math.cos(yaw0 / 2), 0, 0, math.sin(yaw0 / 2), 0, 0, 0.0])
    ctl, xs, cmds = closed_loop("coni-pid", vehicle, params, 6.0, x0=x0)
    assert np.hypot(xs[-50:, IX_UI], xs[-50:, IX_VI]).max() < 40.0


def test_reference_quaternions_are_aligned_to_the_state_hemisphere():
    from uav_agent.control.mpc import align_quaternion_reference

    x_ref = np.zeros((4, 13))
    yaw = np.array([3.0, 3.1, 3.2, 3.3])  # crosses yaw = pi, where a naive q_w changes sign
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    q[2:] *= -1.0  # canonicalized (w >= 0) quaternions flip at yaw = pi
    x_ref[:, 6:10] = q
    out = align_quaternion_reference(x_ref, q0=np.array([np.cos(1.5), 0, 0, np.sin(1.5)]))
    assert np.all(np.sum(out[1:, 6:10] * out[:-1, 6:10], axis=1) > 0.9)
    assert np.allclose(np.abs(out[:, 6:10]), np.abs(q))


def test_face_target_yaw_keeps_heading_when_passing_over_the_target():
    from uav_agent.control.controllers import face_target_yaw

    # fly along +x_N straight over the UGV: the bearing flips by 180 deg at the crossing
    xs = np.linspace(-2.0, 2.0, 41)
    yaw = face_target_yaw(np.stack([xs, np.zeros_like(xs)], axis=1), yaw0=0.1, min_distance_m=0.3)
    assert np.allclose(yaw, 0.0, atol=1e-12)  # faces along the track throughout, no 180 deg turn
    # off to the side the reference turns with the bearing, continuously
    yaw = face_target_yaw(np.stack([xs, np.full_like(xs, 1.0)], axis=1), yaw0=0.0, min_distance_m=0.3)
    assert np.max(np.abs(np.diff(yaw))) < 0.2
