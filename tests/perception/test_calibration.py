"""common.camera.CameraCalibration: the simulated camera, OpenCV FileStorage files (round trip and
bad files, one-line errors naming file and field), and the lens model's maps."""

import math

import cv2
import numpy as np
import pytest

from common.camera import (DEFAULT_CALIBRATION, CalibrationError, CameraCalibration, load_calibration,
                           save_calibration)
from common.config import CameraConfig


def test_from_camera_config_is_the_simulated_camera():
    c = CameraCalibration.from_camera_config(CameraConfig())
    assert (c.width_px, c.height_px) == (640, 480)
    assert c.fx_px == pytest.approx(320 / math.tan(math.radians(53)))
    assert c.fy_px == pytest.approx(240 / math.tan(math.radians(46.5)))
    assert (c.cx_px, c.cy_px) == (319.5, 239.5)
    assert c.fx_px == pytest.approx(241.137, abs=1e-3) and not np.any(c.dist)


def test_shipped_sim_calibration_is_the_config_camera_with_mild_distortion(calib):
    ref = CameraCalibration.from_camera_config(CameraConfig())
    np.testing.assert_allclose(calib.K, ref.K)
    assert calib.dist.shape == (5,) and calib.dist[0] < 0  # barrel
    assert 0 < np.abs(calib.dist).max() < 0.1
    # barrel distortion keeps the whole pinhole field of view inside the image
    edge_rays = np.array([[320 / calib.fx_px, 0, 1], [0, 240 / calib.fy_px, 1], [320 / calib.fx_px, 240 / calib.fy_px, 1]])
    uv = calib.project_px(edge_rays)
    assert np.all(uv[:, 0] < 639.5) and np.all(uv[:, 1] < 479.5)
    from common.config import CONFIG_DIR

    assert "not measured on a real lens" in (CONFIG_DIR / DEFAULT_CALIBRATION).read_text()  # says where it came from


@pytest.mark.parametrize("suffix", [".yaml", ".xml", ".json"])
def test_filestorage_round_trip(tmp_path, suffix):
    c = CameraCalibration(np.array([[500.0, 0.5, 320.2], [0, 498.0, 241.7], [0, 0, 1]]),
                          np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01, 0.0, 0.0, 0.001]), 640, 480)
    path = tmp_path / f"cam{suffix}"
    save_calibration(c, path, comment="test camera")
    back = load_calibration(path)
    np.testing.assert_array_equal(back.K, c.K)
    np.testing.assert_array_equal(back.dist, c.dist)
    assert back.size == (640, 480)


def test_reads_what_opencv_calibration_tools_write(tmp_path):
    """The layout of OpenCV's calibration sample (extra fields ignored, %YAML:1.0 header)."""
    path = tmp_path / "out_camera_data.yml"
    path.write_text("""%YAML:1.0
---
calibration_time: "Mon Dec 14 10:00:00 2026"
nr_of_frames: 25
image_width: 1280
image_height: 720
board_width: 9
board_height: 6
square_size: 2.5e-02
flags: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 9.1e+02, 0., 6.4e+02, 0., 9.1e+02, 3.6e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.3, 0.1, 0., 0., -0.02 ]
avg_reprojection_error: 0.31
""")
    c = load_calibration(path)
    assert c.size == (1280, 720) and c.fx_px == 910.0 and c.cy_px == 360.0
    np.testing.assert_allclose(c.dist, [-0.3, 0.1, 0, 0, -0.02])


BAD = {
    "does not parse": "camera_matrix: [1, 2\n",
    "field 'camera_matrix' missing": "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                                     "distortion_coefficients: [0, 0, 0, 0, 0]\n",
    "field 'distortion_coefficients' missing": "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n"
                                               "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
                                               "  data: [200, 0, 320, 0, 200, 240, 0, 0, 1]\n",
    "field 'image_width'": None,  # filled below: non-integer width
    "field 'camera_matrix': non-finite": None,
    "field 'distortion_coefficients': non-finite": None,
    "field 'camera_matrix': expected 3x3": None,
    "field 'distortion_coefficients': expected": None,
    "fx and fy must be > 0": None,
}


def _file(K="200, 0, 320, 0, 200, 240, 0, 0, 1", rows=3, dist="0, 0, 0, 0, 0", width="640"):
    return ("%YAML:1.0\n---\n"
            f"image_width: {width}\nimage_height: 480\n"
            f"camera_matrix: !!opencv-matrix\n  rows: {rows}\n  cols: 3\n  dt: d\n  data: [{K}]\n"
            f"distortion_coefficients: [{dist}]\n")


BAD["field 'image_width'"] = _file(width="640.5")
BAD["field 'camera_matrix': non-finite"] = _file(K="200, 0, 320, 0, .nan, 240, 0, 0, 1")
BAD["field 'distortion_coefficients': non-finite"] = _file(dist="0, .inf, 0, 0, 0")
BAD["field 'camera_matrix': expected 3x3"] = _file(K="200, 0, 320, 0, 200, 240", rows=2)
BAD["field 'distortion_coefficients': expected"] = _file(dist="0, 0, 0")
BAD["fx and fy must be > 0"] = _file(K="-200, 0, 320, 0, 200, 240, 0, 0, 1")


@pytest.mark.parametrize("expected, text", list(BAD.items()))
def test_bad_calibration_files_give_one_line_errors(tmp_path, expected, text):
    path = tmp_path / "calib.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as err:
        load_calibration(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and expected in msg, msg


def test_binary_garbage_and_missing_files(tmp_path):
    junk = tmp_path / "junk.yaml"
    junk.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(CalibrationError, match="does not parse"):
        load_calibration(junk)
    with pytest.raises(CalibrationError, match="not found"):
        load_calibration(tmp_path / "nope.yaml")
    with pytest.raises(CalibrationError, match="not a file"):
        load_calibration(tmp_path)


def test_direct_construction_validates():
    with pytest.raises(CalibrationError, match="camera_matrix"):
        CameraCalibration(np.eye(2), np.zeros(5), 640, 480)
    with pytest.raises(CalibrationError, match="image_height"):
        CameraCalibration(np.diag([200.0, 200.0, 1.0]), np.zeros(5), 640, 0)


def test_undistort_inverts_project_and_the_remap_tables(calib):
    rng = np.random.default_rng(0)
    p = np.column_stack([rng.uniform(-1.3, 1.3, 200), rng.uniform(-1.0, 1.0, 200), np.ones(200)])
    uv = calib.project_px(p)
    np.testing.assert_allclose(calib.undistort_normalized(uv), p[:, :2], atol=1e-9)
    pin = calib.undistort_px(uv)
    np.testing.assert_allclose(pin, p[:, :2] * [calib.fx_px, calib.fy_px] + [calib.cx_px, calib.cy_px], atol=1e-6)
    mx, my = calib.distorted_to_pinhole_map()
    assert mx.shape == (480, 640) and mx.dtype == np.float32
    # the corner pixel sees beyond the pinhole image (barrel): the renderer must draw a margin
    assert mx[0, 0] < -25 and my[0, 0] < -20 and mx[-1, -1] > 665
    # remap of a pinhole image with a bright dot lands the dot where project_px puts it
    pinhole = np.zeros((480, 640), np.float32)
    x_n, y_n = 0.9, -0.6
    u0, v0 = x_n * calib.fx_px + calib.cx_px, y_n * calib.fy_px + calib.cy_px
    pinhole[int(round(v0)) - 1:int(round(v0)) + 2, int(round(u0)) - 1:int(round(u0)) + 2] = 1.0
    dist_img = cv2.remap(pinhole, mx, my, cv2.INTER_LINEAR)
    vv, uu = np.unravel_index(np.argmax(dist_img), dist_img.shape)
    ray = [(round(u0) - calib.cx_px) / calib.fx_px, (round(v0) - calib.cy_px) / calib.fy_px, 1.0]
    exp = calib.project_px(np.array([ray]))[0]
    assert abs(uu - exp[0]) <= 1.5 and abs(vv - exp[1]) <= 1.5
