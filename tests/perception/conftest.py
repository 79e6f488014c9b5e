"""Fixtures for the perception tests: the shipped bundle and calibration, and synthetic views of
the bundle plane (``uav_agent.perception.synthetic``: the top view through the plane homography
[r1 r2 t] and the calibration's lens, supersampled -- a fixture, not the simulator's renderer)."""

import numpy as np
import pytest

from common.bundle import load_bundle
from common.camera import DEFAULT_CALIBRATION, load_calibration
from uav_agent.perception.synthetic import camera_pose_looking_at, synthetic_view


@pytest.fixture(scope="session")
def bundle():
    return load_bundle()


@pytest.fixture(scope="session")
def calib():
    return load_calibration(DEFAULT_CALIBRATION)


@pytest.fixture(scope="session")
def view(bundle, calib):
    """view(range_m, tilt, azimuth, off_axis, off_dir, noise=2, seed=0, **kw) ->
    (image, R_C_N, p_N_in_C)."""

    def make(range_m, view_tilt_deg=0.0, view_azimuth_deg=0.0, off_axis_deg=0.0, off_axis_dir_deg=0.0,
             noise=2.0, seed=0, roll_deg=0.0, **kw):
        R, p = camera_pose_looking_at(range_m, view_tilt_deg, view_azimuth_deg, off_axis_deg, off_axis_dir_deg,
                                      roll_deg=roll_deg)
        img = synthetic_view(kw.pop("bundle", bundle), kw.pop("calib", calib), R, p, noise_sigma=noise,
                             rng=np.random.default_rng(seed), **kw)
        return img, R, p

    return make


@pytest.fixture(scope="session")
def rot_err_deg():
    """rot_err_deg(R_a, R_b): angle (deg) of R_a R_b^T."""

    def angle(R_a: np.ndarray, R_b: np.ndarray) -> float:
        c = (np.trace(R_a @ R_b.T) - 1.0) / 2.0
        return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))

    return angle
