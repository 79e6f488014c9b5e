import math

import numpy as np
import pytest

from common.camera import Camera
from common.config import GimbalConfig, VehicleConfig
from common.model import IX_UI, IX_VI, ModelParams
from common.rotations import quat_from_yaw
from sim.sensors import Sensors, relative_state, relative_truth
from sim.ugv import UGVState


def ugv_state(p=(0.0, 0.0), yaw=0.0, v=0.0, a=0.0, w=0.0, t=0.0):
    return UGVState(t_s=t, p_N_in_W=np.array([p[0], p[1], 0.0]), yaw_rad=yaw, v_x=v, a_x=a, omega_z=w)


def test_hover_right_above_the_ugv_sees_it_at_the_image_centre():
    v = VehicleConfig(gimbal=GimbalConfig(p_C_in_B_m=(0.0, 0.0, -0.06)))
    params = ModelParams.from_config(v.camera, v.gimbal)
    h = 2.0
    for yaw in (0.0, 1.0):  # UAV and UGV yawed together
        ugv = ugv_state(p=(3.0, -1.0), yaw=yaw)
        tr = relative_truth(
            np.array([3.0, -1.0, h]), np.zeros(3), quat_from_yaw(yaw), ugv, 0.0, params, Camera.from_config(v.camera)
        )
        assert np.allclose(tr.x[:3], [0.0, 0.0, h])
        assert np.allclose(tr.x[3:6], 0.0)
        assert np.allclose(tr.x[6:10], [1, 0, 0, 0])
        assert tr.x[IX_UI] == pytest.approx(0.0, abs=1e-9) and tr.x[IX_VI] == pytest.approx(0.0, abs=1e-9)
        assert tr.visible and tr.p_N_in_C[2] == pytest.approx(h - 0.06)
        assert tr.horizontal_distance_m == pytest.approx(0.0)


def test_camera_offset_shifts_the_target_down_the_image(vehicle):
    # camera 8 cm ahead of and 6 cm below B: the target appears behind the optical centre -> +v_I
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    x, _ = relative_state(np.array([0, 0, 2.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), ugv_state(), 0.0, params)
    assert x[IX_VI] == pytest.approx(params.fy_px * 0.08 / 1.94)
    assert x[IX_UI] == pytest.approx(0.0, abs=1e-9)


def test_relative_velocity_is_the_rate_of_p_B_in_N_seen_in_N(vehicle):
    """Finite difference of p_B_in_N along a world motion with a moving, turning UGV."""
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    v_B = np.array([1.0, -0.5, 0.2])
    v_x, w = 2.0, 0.4

    def at(t):
        yaw = 0.3 + w * t
        r = v_x / w
        p_N = np.array([r * math.sin(yaw) - r * math.sin(0.3), -r * math.cos(yaw) + r * math.cos(0.3)])
        ugv = ugv_state(p=p_N, yaw=yaw, v=v_x, w=w, t=t)
        return relative_state(np.array([1.0, 2.0, 3.0]) + v_B * t, v_B, quat_from_yaw(0.1), ugv, 0.2, params)[0]

    h = 1e-6
    fd = (at(1.0 + h)[:3] - at(1.0 - h)[:3]) / (2 * h)
    assert np.allclose(at(1.0)[3:6], fd, atol=1e-6)
    # attitude of B in N: relative yaw 0.1 - (0.3 + 0.4)
    q = at(1.0)[6:10]
    assert np.allclose(q, quat_from_yaw(0.1 - 0.7), atol=1e-12)


def test_visibility_and_behind_camera(vehicle):
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    cam = Camera.from_config(vehicle.camera)
    # target straight ahead horizontally with the camera pointed down: depth ~0 -> not visible
    tr = relative_truth(np.array([-5.0, 0, 0.06]), np.zeros(3), np.array([1.0, 0, 0, 0]), ugv_state(), 0.0, params, cam)
    assert not tr.visible
    # UAV below the target plane (camera looking down, target above) -> behind, no projection
    x, pc = relative_state(np.array([0, 0, -1.0]), np.zeros(3), np.array([1.0, 0, 0, 0]), ugv_state(), 0.0, params)
    assert pc[2] < 0 and math.isnan(x[IX_UI])


def _truth(vehicle, p_B_in_W, theta=0.0):
    params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
    return relative_truth(
        np.asarray(p_B_in_W, float), np.zeros(3), np.array([1.0, 0, 0, 0]), ugv_state(), theta, params,
        Camera.from_config(vehicle.camera),
    )


def test_latency_noise_and_hold_last_seen(vehicle, sim_cfg):
    cfg = sim_cfg.noiseless()
    cfg = cfg.model_copy(update={"measurement": cfg.measurement.model_copy(update={"pose_latency_s": 0.02, "image_latency_s": 0.03})})
    s = Sensors(vehicle, cfg, np.random.default_rng(0))
    s.sample_ugv(ugv_state())
    xs = [0.0, 0.1, 0.2, 0.3, 0.4]
    obs = [s.observe(0.01 * k, _truth(vehicle, [x, 0, 2.0])) for k, x in enumerate(xs)]
    # pose delayed by 2 periods, image by 3 (the first samples repeat until the line fills)
    assert [o.x[0] for o in obs] == pytest.approx([0.0, 0.0, 0.0, 0.1, 0.2])
    u_truth = [_truth(vehicle, [x, 0, 2.0]).x[IX_VI] for x in xs]
    assert [o.x[IX_VI] for o in obs] == pytest.approx([u_truth[0]] * 4 + [u_truth[1]])
    # the target leaves the image: image coords hold the last seen values, flag drops after the latency
    out = obs + [s.observe(0.05 + 0.01 * k, _truth(vehicle, [30.0, 0, 0.5])) for k in range(6)]
    flags = [o.target_visible for o in out]
    assert flags == [True] * 8 + [False] * 3  # 5 visible + 3 still in the delay line
    assert all(o.x[IX_VI] == pytest.approx(out[7].x[IX_VI]) for o in out[8:])
    assert out[-1].x[0] == pytest.approx(30.0)


def test_noise_levels(vehicle, sim_cfg):
    s = Sensors(vehicle, sim_cfg, np.random.default_rng(1))
    tr = _truth(vehicle, [0.5, 0.2, 2.0], theta=0.1)
    samples = np.array([np.concatenate([s.measure(tr)[0], s.measure(tr)[1]]) for _ in range(3000)])
    m = sim_cfg.measurement
    assert np.std(samples[:, 0:3], axis=0) == pytest.approx([m.position_sigma_m] * 3, rel=0.1)
    assert np.std(samples[:, 3:6], axis=0) == pytest.approx([m.velocity_sigma_m_s] * 3, rel=0.1)
    assert np.std(samples[:, -2:], axis=0) == pytest.approx([m.image_sigma_px] * 2, rel=0.1)
    assert np.allclose(np.linalg.norm(samples[:, 6:10], axis=1), 1.0)
    # 3-D position error ~ the paper's 3.4 cm
    assert np.sqrt(np.mean(np.sum((samples[:, 0:3] - tr.x[:3]) ** 2, axis=1))) == pytest.approx(0.034, abs=0.004)


def test_ugv_motion_messages_are_delivered_once_after_their_latency(vehicle, sim_cfg):
    cfg = sim_cfg.noiseless()
    cfg = cfg.model_copy(update={"ugv_motion": cfg.ugv_motion.model_copy(update={"latency_s": 0.02})})
    s = Sensors(vehicle, cfg, np.random.default_rng(0))
    delivered = []  # (arrival time, message)
    for k in range(200):  # 2 s at 100 Hz, messages at 50 Hz
        t = 0.01 * k
        if k % 2 == 0:
            s.sample_ugv(ugv_state(v=t, a=1.0, w=0.1, t=t))
        delivered += [(t, m) for m in s.deliver_ugv(t)]
    arrivals = np.array([t for t, _ in delivered])
    stamps = np.array([m.stamp_s for _, m in delivered])
    assert arrivals[0] == 0.0 and stamps[0] == 0.0  # the first message is there at once
    assert np.allclose(arrivals[1:] - stamps[1:], 0.02)  # the others after the latency
    assert np.allclose(np.diff(stamps), 0.02) and len(set(stamps)) == len(stamps)  # each once, in order
    assert stamps[-1] == pytest.approx(1.98 - 0.02) and delivered[-1][1].v_x == pytest.approx(1.96)
    assert all(m.a_x == 1.0 and m.omega_z == 0.1 for _, m in delivered)
