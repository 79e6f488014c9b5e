import numpy as np
import pytest

from sim.config import RenderConfig
from sim.render.textures import PlanarTexture

# a calibration with a principal point off centre and a moderate wide-angle distortion
K_TEST = np.array([[241.2, 0.0, 322.3], [0.0, 228.1, 236.8], [0.0, 0.0, 1.0]])
DIST_TEST = np.array([-0.08, 0.012, 4e-4, -3e-4, -0.001])
SIZE = (640, 480)


@pytest.fixture(scope="session")
def calib():
    return K_TEST, DIST_TEST, SIZE


@pytest.fixture(scope="session")
def flat_cfg():
    """Ideal rendering (no noise, blur, PSF, exposure changes) of a uniform 100 DN ground."""
    cfg = RenderConfig().ideal()
    ground = cfg.ground.model_copy(
        update={"structure_dn": 0.0, "material_dn": 0.0, "grain_dn": 0.0, "seams_per_100m2": 0.0, "mean_dn": 100.0}
    )
    return cfg.model_copy(update={"ground": ground, "clutter": cfg.clutter.model_copy(update={"per_100m2": 0.0})})


def dots_texture(m_per_px=0.002, size_m=(0.8, 0.6), radius_m=0.012):
    """White print with black dots; returns the texture and the dots' centres in N (k, 3)."""
    import cv2

    w, h = int(round(size_m[0] / m_per_px)), int(round(size_m[1] / m_per_px))
    img = np.full((h, w), 255, np.uint8)
    pts = []
    for x in np.linspace(-0.3, 0.3, 5):
        for y in np.linspace(-0.2, 0.2, 4):
            col = x / m_per_px + (w - 1) / 2
            row = -y / m_per_px + (h - 1) / 2
            cv2.circle(img, (int(round(col * 16)), int(round(row * 16))), int(round(radius_m / m_per_px * 16)), 0, -1,
                       cv2.LINE_AA, 4)
            pts.append([x, y, 0.0])
    return PlanarTexture(img, m_per_px), np.array(pts)


@pytest.fixture(scope="session")
def dots():
    return dots_texture()
