"""A synthetic session through the real rerun SDK to an .rrd, read back with rerun.chunk.RrdReader:
the entities, their component types and counts (rate limits), the frames of the 3-D scene,
``rerun rrd verify``."""

from __future__ import annotations


import numpy as np
import pytest

from common import telemetry as T
from common.config import CameraConfig, GimbalConfig
from common.rotations import quat_to_rot
from common.telemetry import Telemetry, TelemetryConfig, verify_rrd
from uav_agent.telemetry import UAVTelemetry

DURATION_S, RATE_HZ = 4.0, 50.0


@pytest.fixture(scope="module")
def session(module_tmp_path, synthetic):
    """All three loggers in one process, 4 s at 50 Hz, stamps from 1000 s, origin 990 s."""
    path = module_tmp_path / "session.rrd"
    tele = Telemetry(TelemetryConfig(rrd=str(path), recording_id="session-test", time_origin_s=990.0),
                     node="test", strict=True)
    synthetic.run_all(tele, DURATION_S, RATE_HZ, t0=1000.0)
    tele.close()
    st = tele.stats()
    assert st.errors == 0 and st.rejected == 0 and st.dropped_full == 0, st
    return path


def test_one_recording_with_its_blueprint(session, read_rrd):
    rrd = read_rrd(session)
    assert [(r.application_id, r.recording_id) for r in rrd.recordings] == [("copa", "session-test")]
    assert len(rrd.blueprints) == 1


def test_expected_entities_and_component_types(session, read_rrd):
    rrd = read_rrd(session)
    expect_temporal = {
        T.UAV_IMAGE: "EncodedImage:blob",  # JPEG by default
        T.UAV_TAGS: "LineStrips2D:strips",
        T.UAV_TARGET_PX: "Points2D:positions",
        T.UAV_ESTIMATE_PX: "Points2D:positions",
        T.UAV_SCENE_BODY: "Transform3D:quaternion",
        T.UAV_SCENE_CAMERA: "Transform3D:mat3x3",
        T.UAV_SCENE_REFERENCE: "LineStrips3D:strips",
        T.UAV_SCENE_PLAN: "Points3D:positions",
        T.UAV_SCENE_UGV_FORECAST: "LineStrips3D:strips",
        f"{T.UAV_SERIES_IMAGE}/u_I_px": "Scalars:scalars",
        f"{T.UAV_SERIES_ATTITUDE}/body_pitch_deg": "Scalars:scalars",
        f"{T.UAV_SERIES_A_X}/forecast_1s": "Scalars:scalars",
        f"{T.UAV_SERIES_OMEGA_Z}/measured": "Scalars:scalars",
        T.UAV_SERIES_MPC_TIME: "Scalars:scalars",
        f"{T.UAV_SERIES_MPC_QP}/iterations": "Scalars:scalars",
        f"{T.UAV_SERIES_MPC_DISTURBANCE}/x": "Scalars:scalars",
        f"{T.UAV_SERIES_ESTIMATOR}/att_std_deg/yaw": "Scalars:scalars",
        f"{T.UAV_SERIES_LINK}/ugv_motion": "Scalars:scalars",
        T.UAV_MODE: "StateChange:state",
        T.UAV_LOG: "TextLog:text",
        "ugv/ugv1/encoders/left_ticks": "Scalars:scalars",
        "ugv/ugv1/wheels/right_m_s": "Scalars:scalars",
        "ugv/ugv1/estimate/valid": "Scalars:scalars",
        "ugv/ugv1/log": "TextLog:text",
        T.SIM_WORLD_UAV: "Transform3D:translation",
        T.SIM_WORLD_UGV_PATH: "LineStrips3D:strips",
        T.SIM_IN_N_UAV: "Transform3D:quaternion",
        f"{T.SIM_SERIES_IMAGE}/v_I_px": "Scalars:scalars",
        f"{T.SIM_SERIES_UGV}/omega_z_rad_s": "Scalars:scalars",
        T.SIM_LOG: "TextLog:text",
    }
    for entity, component in expect_temporal.items():
        assert component in rrd.components[entity], (entity, sorted(rrd.components[entity]))
    expect_static = {
        T.UAV_CAMERA: "Pinhole:image_from_camera",
        T.UAV_IMAGE_CENTRE: "LineStrips2D:strips",
        T.UAV_SCENE_CAMERA: "Pinhole:image_from_camera",
        T.UAV_SCENE_BODY: "Boxes3D:half_sizes",
        T.UAV_SCENE_UGV: "TransformAxes3D:axis_length",
        T.UAV_MODE: "StateConfiguration:values",
        f"{T.UAV_SERIES_A_X}/measured": "SeriesLines:names",
        T.SIM_WORLD_UGV: "Boxes3D:half_sizes",
    }
    for entity, component in expect_static.items():
        assert component in rrd.static[entity], (entity, sorted(rrd.static[entity]))
    prefixes = {e.split("/")[0] for e in rrd.entities()} - {"__properties"}
    assert prefixes == {"uav", "ugv", "sim"}


def test_rates_follow_the_limits(session, read_rrd):
    rrd = read_rrd(session)
    n = int(DURATION_S * RATE_HZ)
    r = TelemetryConfig().rates
    assert rrd.rows[T.UAV_IMAGE] == pytest.approx(DURATION_S * r.image_hz, abs=1)
    assert rrd.rows[T.UAV_SCENE_BODY] == pytest.approx(DURATION_S * r.scene_hz, abs=1)
    assert rrd.rows[T.UAV_SCENE_REFERENCE] == pytest.approx(DURATION_S * r.path_hz, abs=1)
    assert rrd.rows[f"{T.UAV_SERIES_LINK}/camera"] == pytest.approx(DURATION_S * r.health_hz, abs=1)
    assert rrd.rows[T.UAV_SERIES_MPC_TIME] == n  # 50 Hz input under the 50 Hz series limit: all
    # the mode is logged on changes only: nominal -> degraded -> nominal -> failsafe, with a text each
    modes = rrd.column(T.UAV_MODE, "StateChange:state")[1]
    assert [m[0] for m in modes] == ["nominal", "degraded", "nominal", "failsafe"]
    texts = [v[0] for v in rrd.column(T.UAV_LOG, "TextLog:text")[1]]
    assert [x for x in texts if x.startswith("mode")] == [
        "mode nominal", "mode nominal -> degraded: camera frames late", "mode degraded -> nominal",
        "mode nominal -> failsafe: lost the UGV link"]
    _, levels = rrd.column(T.UAV_LOG, "TextLog:level")
    assert "ERROR" in [v[0] for v in levels]


def test_time_line_is_stamp_minus_origin(session, read_rrd):
    rrd = read_rrd(session)
    t, _ = rrd.column(T.UAV_SERIES_MPC_TIME, "Scalars:scalars")
    assert t[0] == pytest.approx(10.0) and t[-1] == pytest.approx(10.0 + DURATION_S - 1 / RATE_HZ)
    # the 1-s-ahead forecast is drawn at the time it forecasts
    t_ahead, _ = rrd.column(f"{T.UAV_SERIES_A_X}/forecast_1s", "Scalars:scalars")
    assert t_ahead[0] == pytest.approx(11.0)


def test_rrd_verify_passes(session):
    verify_rrd(session)  # raises on failure


def test_camera_frustum_and_body_pose_are_in_N(session, read_rrd):
    """Projecting N's origin through the logged UAV transforms (body: translation + xyzw
    quaternion; camera: translation + column-major mat3x3) with the true position gives the
    true (u_I, v_I) the simulator logged: checks the frames and rerun's conventions."""
    rrd = read_rrd(session)
    cam, gim = CameraConfig(), GimbalConfig()

    def by_t(entity, component):
        t, v = rrd.column(entity, component)
        return {round(tt, 6): vv for tt, vv in zip(t, v)}

    quats = by_t(T.UAV_SCENE_BODY, "Transform3D:quaternion")
    mats = by_t(T.UAV_SCENE_CAMERA, "Transform3D:mat3x3")
    cam_t = by_t(T.UAV_SCENE_CAMERA, "Transform3D:translation")
    p_true = by_t(T.SIM_IN_N_UAV, "Transform3D:translation")
    u_true = by_t(f"{T.SIM_SERIES_IMAGE}/u_I_px", "Scalars:scalars")
    v_true = by_t(f"{T.SIM_SERIES_IMAGE}/v_I_px", "Scalars:scalars")
    common_t = sorted(set(quats) & set(p_true) & set(u_true))
    assert len(common_t) > 30
    np.testing.assert_allclose(np.array(cam_t[common_t[0]][0]), gim.p_C_in_B_m, atol=1e-6)
    for t in common_t:
        qx, qy, qz, qw = quats[t][0]
        R_N_B = quat_to_rot(np.array([qw, qx, qy, qz]))
        R_B_C = np.array(mats[t][0]).reshape(3, 3).T  # column-major
        p_C_in_N = np.array(p_true[t][0]) + R_N_B @ np.array(cam_t[t][0])
        p_N_in_C = (R_N_B @ R_B_C).T @ (-p_C_in_N)
        assert p_N_in_C[2] > 0.0  # in front of the camera
        u, v = cam.fx_px * p_N_in_C[0] / p_N_in_C[2], cam.fy_px * p_N_in_C[1] / p_N_in_C[2]
        assert u == pytest.approx(u_true[t][0], abs=0.05) and v == pytest.approx(v_true[t][0], abs=0.05)


def test_target_pixel_is_principal_point_plus_uv(tmp_path, read_rrd, clean_env):
    cam = CameraConfig()
    tele = Telemetry(TelemetryConfig(rrd=str(tmp_path / "c.rrd"), image_jpeg_quality=None), strict=True)
    uav = UAVTelemetry(tele, cam, GimbalConfig())
    corners = {7: np.array([[10.0, 10.0], [20.0, 10.0], [20.0, 20.0], [10.0, 20.0]])}
    uav.camera(0.0, np.zeros((cam.height_px, cam.width_px, 3), np.uint8), corners, (12.0, -30.0))
    uav.camera(1.0, np.zeros((cam.height_px, cam.width_px), np.uint8), {}, None)  # nothing seen: cleared
    tele.close()
    rrd = read_rrd(tmp_path / "c.rrd")
    assert "Image:buffer" in rrd.components[T.UAV_IMAGE]  # raw pixels when JPEG is off
    _, pts = rrd.column(T.UAV_TARGET_PX, "Points2D:positions")
    assert pts[0][0] == pytest.approx([cam.width_px / 2 + 12.0, cam.height_px / 2 - 30.0])
    _, labels = rrd.column(T.UAV_TAGS, "LineStrips2D:labels")
    assert labels[0] == ["7"]
    _, strips = rrd.column(T.UAV_TAGS, "LineStrips2D:strips")
    assert len(strips[0][0]) == 5  # closed quad
    assert rrd.rows[T.UAV_TAGS] == 2 and rrd.rows[T.UAV_TARGET_PX] == 2  # the second row is the clear


def test_rate_limit_100hz_input_10hz_images(tmp_path, read_rrd, clean_env):
    cfg = TelemetryConfig(rrd=str(tmp_path / "r.rrd"), rates={"image_hz": 10.0}, send_blueprint=False)
    tele = Telemetry(cfg, strict=True)
    uav = UAVTelemetry(tele, CameraConfig(), GimbalConfig())
    img = np.zeros((480, 640), np.uint8)
    for k in range(300):  # 3 s at 100 Hz
        uav.camera(k / 100.0, img, {}, None)
        if tele.pending() > 200:
            tele.wait_idle()
    tele.close()
    st = tele.stats()
    assert st.dropped_full == 0
    n = read_rrd(tmp_path / "r.rrd").rows[T.UAV_IMAGE]
    assert n == 30 and st.skipped_rate == 270
