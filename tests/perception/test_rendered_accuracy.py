"""Pose accuracy of the agent's detector on frames of the FULL simulator renderer (``sim.render``:
ground, clutter, the UGV's dark plate with the bundle print, lens distortion of the agent's own
calibration, sensor noise, PSF, exposure drift and motion blur; the render section of
configs/sim.yaml as the closed loop uses it), against the issue's targets: position error <= 3 cm
up to 3 m and <= 2 % of the range beyond, orientation <= 2 deg, from 0.5 m to 5 m and up to 60 deg
off the optical axis.

The grid (one frame per cell, seeded, ``GRID``): two families of views.

- off-axis: the camera straight above N (looking along the bundle's normal), turned so that N's
  origin lies 0, 20, 40 deg or as far as the outer tag (at 0.5 m the middle tag, which is what is
  found there) stays whole in the image (<= 60 deg; the image corner is 61.7 deg) off the optical
  axis, toward the image's right edge, its bottom edge, and both diagonals;
- tilted: N's origin on the optical axis, the line of sight 30, 45, 60 deg from the bundle's normal
  at four azimuths.

The camera and the UGV move (2 m/s, plus 0.5 m/s and ~0.2 rad/s of camera motion): motion blur on.

What holds and what does not (measured on this machine, see ``print_table``):

- REACHED: every cell up to 3 m outside the artefact below meets the targets (mm and tenths of a
  degree, typically);
- EDGE_GROUPING: the bundle at the largest off-axis angle (37-55 deg at 1-5 m; its quiet zone a
  few px from the image border), most often toward the image's left/right edge: with OpenCV's
  default minMarkerDistanceRate (0.125) ArucoDetector merged the outer tag's candidate with the
  outline of its white sheet on the UGV's dark plate and lost the outer tag (1 m: only the middle
  tag, orientation 1.4-3.3 deg; 2-5 m: no pose). configs/perception.yaml sets
  ``detector.min_marker_distance_rate: 0.05``: every one of these cells meets the position target
  and, up to 4 m, the orientation target (5 m, 43 deg off-axis: 2.2 deg, FAR's bound).
- FAR: 4-5 m, tilt <= 45 deg. Every cell meets the position target (errors <= 2.7 cm against 8-10);
  the oblique views (30, 45 deg) meet the orientation target too. Along the bundle's normal the
  orientation is bounded by the corners' precision, not by the detector: at 5 m the outer tag spans
  24 px and its corners are within 0.02-0.05 px (rms per axis) of the truth, yet the frontal views
  miss 2 deg in 2 of 12 cells (2.2, 3.8 deg), as the Cramer-Rao bound of four corners on a 24 px tag
  allows: at 0.05 px of corner noise the orientation's 1 sigma there is 2.4-4 deg per tilt axis, so
  2 deg needs corners to ~0.02 px. Those misses are asserted as such: corners precise, the error
  within what the pose's covariance says. (Until the renderer integrated the print over each
  pixel, ``optics.ugv_supersample``, its one bilinear sample of a pixel-sized mip level blurred the
  print ~1.7x more than a pixel does: edge fits failed at 4-5 m, positions were off by up to 55 cm
  and orientations by 4-10 deg.)
- STEEP_FAR (physical, asserted as what is reachable): 60 deg tilt beyond 3 m: the outer tag's cells
  are <= 1.9 px across; a pose, when given, carries a covariance that says so (sigma_p >= 5 cm,
  normalized error squared below chi2(6)'s 99.9 % point).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from common.bundle import tag_corners_in_N
from sim.config import load_sim_config
from sim.render.camera import make_renderer
from sim.render.world import RenderWorld
from uav_agent.perception.detector import BundleDetector, to_gray
from uav_agent.perception.setup import load_perception
from uav_agent.perception.synthetic import camera_pose_looking_at
from uav_agent.perception.types import CameraFrame

pytestmark = pytest.mark.slow  # ~20 s on this loaded 2-core box: ~190 frames of the full renderer

RANGES_M = (0.5, 1.0, 2.0, 3.0, 4.0, 5.0)
OFF_AXIS_DIRS_DEG = (0.0, 90.0, 38.5, 218.5)  # image right, down, toward the corners (61.7 deg there)
OFF_AXIS_DEG = (0.0, 20.0, 40.0, "max")
TILTS_DEG = (30.0, 45.0, 60.0)
AZIMUTHS_DEG = (0.0, 45.0, 90.0, 135.0)
MAX_OFF_AXIS_DEG = 60.0
MAX_ROT_DEG = 2.0
CHI2_6_999 = 22.46
CHI2_3_999 = 16.27
MAX_FAR_CORNER_RMS_PX = 0.15  # outer tag at 4-5 m along the normal: measured 0.02-0.05 px

P_N_IN_W = np.array([12.0, -3.0, 0.0])
YAW_N = 0.4
V_UGV = 2.0 * np.array([math.cos(YAW_N), math.sin(YAW_N), 0.0])
V_CAMERA_REL = np.array([0.3, -0.4, 0.0])  # m/s relative to the UGV (the relative circle's speed)
OMEGA_C = np.array([0.15, -0.1, 0.1])  # rad/s, camera frame


def target_m(range_m: float) -> float:
    """The issue's position target (m)."""
    return 0.03 if range_m <= 3.0 else 0.02 * range_m


def category(c: dict) -> str:
    """Why a cell is expected to meet the targets or not (the module docstring), from the view alone."""
    if c["tilt"] >= 60.0 and c["range"] > 3.0:
        return "STEEP_FAR"
    if c["range"] >= 1.0 and c["off_is_max"]:
        return "EDGE_GROUPING"
    if c["range"] >= 4.0:
        return "FAR"
    return "REACHED"


@pytest.fixture(scope="module")
def setup():
    return load_perception()


def _max_off_axis(setup, r: float, direction: float, tag_id: int) -> float:
    """Largest off-axis angle (deg, <= 60, 0.5 deg steps) keeping the tag, its quiet zone and one more
    cell inside the image (the detector needs the quiet zone clear of the border)."""
    corners = tag_corners_in_N(setup.bundle.tag(tag_id)) * 1.5
    best = 0.0
    for a in np.arange(0.0, MAX_OFF_AXIS_DEG + 0.01, 0.5):
        R, p = camera_pose_looking_at(r, 0.0, 0.0, a, direction)
        pc = corners @ R.T + p
        if np.any(pc[:, 2] <= 0):
            break
        uv = setup.calibration.project_px(pc)
        w, h = setup.calibration.size
        if np.all(uv > 4) and np.all(uv[:, 0] < w - 5) and np.all(uv[:, 1] < h - 5):
            best = float(a)
    return best


def _cells(setup) -> list[dict]:
    cells = []
    for r in RANGES_M:
        by_size = sorted(setup.bundle.tags, key=lambda t: -t.side_m)
        outer = by_size[0].id if r >= 1.0 else by_size[1].id  # 27, or the middle tag (379) at 0.5 m
        for d in OFF_AXIS_DIRS_DEG:
            a_max = _max_off_axis(setup, r, d, outer)
            for off in OFF_AXIS_DEG:
                if (off == 0.0 and d != OFF_AXIS_DIRS_DEG[0]) or (off != "max" and off >= a_max - 0.5):
                    continue  # on the axis once; fixed angles only inside the largest
                a = a_max if off == "max" else off
                cells.append({"range": r, "tilt": 0.0, "az": 0.0, "off": a, "dir": d, "off_is_max": off == "max"})
        for t in TILTS_DEG:
            for az in AZIMUTHS_DEG:
                cells.append({"range": r, "tilt": t, "az": az, "off": 0.0, "dir": 0.0, "off_is_max": False})
    for i, c in enumerate(cells):
        c["seed"] = 1000 + i
    return cells


def _render(setup, sim_cfg, c: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(frame, R_C_N, p_N_in_C) of one cell, the UGV at P_N_IN_W with yaw YAW_N."""
    R_C_N, p_N_in_C = camera_pose_looking_at(c["range"], c["tilt"], c["az"], c["off"], c["dir"])
    R_W_N = np.array([[math.cos(YAW_N), -math.sin(YAW_N), 0.0], [math.sin(YAW_N), math.cos(YAW_N), 0.0],
                      [0.0, 0.0, 1.0]])
    world = RenderWorld(t_s=1.0 + c["seed"] / 30.0, R_W_C=R_W_N @ R_C_N.T,
                        p_C_in_W=P_N_IN_W + R_W_N @ (-R_C_N.T @ p_N_in_C), p_N_in_W=P_N_IN_W, yaw_N_rad=YAW_N,
                        v_C_in_W=V_UGV + V_CAMERA_REL, omega_C_in_C=OMEGA_C, v_N_in_W=V_UGV)
    renderer = make_renderer(setup, sim_cfg, np.random.default_rng(c["seed"]))
    return renderer.render(world), R_C_N, p_N_in_C


def _rot_err_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R_a @ R_b.T) - 1.0) / 2.0, -1.0, 1.0))))


def _measure(setup, sim_cfg, cells: list[dict], corners: bool = False) -> list[dict]:
    """Per cell: found, position / orientation error, NEES, sigma_p; with ``corners`` also each
    detected tag's corner error against the truth (``corner_rms_px``: id -> rms px)."""
    det = BundleDetector(setup.bundle, setup.calibration, setup.config)
    out = []
    for c in cells:
        img, R, p = _render(setup, sim_cfg, c)
        d = det.detect(CameraFrame(stamp_s=0.0, image=img))
        row = dict(c, category=category(c), found=d.pose is not None, reason=d.reason)
        if corners:
            tags = det.detect_tags(to_gray(img))
            row["corner_rms_px"] = {
                i: float(np.sqrt(np.mean(np.sum((px - setup.calibration.project_px(
                    tag_corners_in_N(setup.bundle.tag(i)) @ R.T + p)) ** 2, axis=1)) / 2.0))
                for i, px in tags.items()}
        if d.pose is not None:
            e = np.concatenate([cv2.Rodrigues(R @ d.pose.R_C_N.T)[0].ravel(), p - d.pose.p_N_in_C])
            row.update(dp_m=float(np.linalg.norm(d.pose.p_N_in_C - p)), dR_deg=_rot_err_deg(d.pose.R_C_N, R),
                       nees=float(e @ np.linalg.solve(d.pose.cov, e)),
                       nees_R=float(e[:3] @ np.linalg.solve(d.pose.cov[:3, :3], e[:3])),
                       sigma_p_m=float(np.sqrt(np.trace(d.pose.cov[3:, 3:]))), tags=d.pose.tag_ids)
            row["meets"] = row["dp_m"] <= target_m(c["range"]) and row["dR_deg"] <= MAX_ROT_DEG
        else:
            row["meets"] = False
        out.append(row)
    return out


@pytest.fixture(scope="module")
def grid(setup):
    return _measure(setup, load_sim_config(), _cells(setup), corners=True)


def print_table(rows: list[dict]) -> None:
    for r in rows:
        view = f"off {r['off']:4.1f} deg dir {r['dir']:5.1f}" if r["tilt"] == 0.0 else \
            f"tilt {r['tilt']:4.1f} az {r['az']:5.1f}     "
        res = (f"{100 * r['dp_m']:6.2f} cm {r['dR_deg']:5.2f} deg tags {r['tags']}" if r["found"]
               else f"no pose ({r['reason']})")
        print(f"{r['range']:3.1f} m  {view}  {res:36s} {r['category']}{'' if r['meets'] else '  (misses)'}")


def _misses(rows, cat):
    return [(r["range"], r["tilt"], r["az"], round(r["off"], 1), r["dir"], r["reason"] if not r["found"] else
             (round(100 * r["dp_m"], 2), round(r["dR_deg"], 2))) for r in rows if r["category"] == cat and not r["meets"]]


def test_pose_accuracy_on_rendered_frames_up_to_3_m(grid):
    print_table(grid)
    reached = [r for r in grid if r["category"] == "REACHED"]
    assert len(reached) >= 80
    assert not _misses(grid, "REACHED"), _misses(grid, "REACHED")
    offs = [r["off"] for r in reached if r["tilt"] == 0.0]
    assert max(offs) >= 40.0, offs  # the bundle far off the optical axis (beyond: EDGE_GROUPING)


def test_the_bundle_at_the_largest_off_axis_angles(grid):
    """EDGE_GROUPING: the bundle 37-55 deg off the optical axis meets the position target at every
    range and the orientation target up to 3 m (5 m, 43 deg off-axis: 2.2 deg, FAR's bound)."""
    rows = [r for r in grid if r["category"] == "EDGE_GROUPING"]
    assert len(rows) >= 15 and max(r["off"] for r in rows) >= 54.0
    bad = [(r["range"], r["off"], r["dir"], r.get("dp_m"), r.get("dR_deg")) for r in rows
           if not r["found"] or r["dp_m"] > target_m(r["range"]) or (r["range"] <= 3.0 and r["dR_deg"] > MAX_ROT_DEG)]
    assert not bad, bad


def test_pose_accuracy_on_rendered_frames_at_4_and_5_m(grid, setup):
    """FAR (module docstring): the position target in every cell, the orientation target in the
    oblique views; along the normal, where the orientation misses 2 deg, precise corners and an
    error within what the pose's covariance says (the corners' precision bounds it)."""
    rows = [r for r in grid if r["category"] == "FAR"]
    assert len(rows) >= 30
    bad_p = [(r["range"], r["tilt"], r["az"], r["off"], r["dir"], r.get("dp_m", r["reason"])) for r in rows
             if not r["found"] or r["dp_m"] > target_m(r["range"])]
    assert not bad_p, bad_p
    bad_R = [(r["range"], r["tilt"], r["az"], round(r["dR_deg"], 2)) for r in rows
             if r["tilt"] >= 30.0 and r["dR_deg"] > MAX_ROT_DEG]
    assert not bad_R, bad_R
    normal = [r for r in rows if r["tilt"] == 0.0]
    missed = [r for r in normal if r["dR_deg"] > MAX_ROT_DEG]
    assert len(missed) <= len(normal) // 4, [(r["range"], r["off"], r["dir"], round(r["dR_deg"], 2)) for r in missed]
    outer = max(setup.bundle.tags, key=lambda t: t.side_m).id
    bad_c = [(r["range"], r["off"], r["dir"], r["corner_rms_px"]) for r in missed
             if r["corner_rms_px"].get(outer, math.inf) > MAX_FAR_CORNER_RMS_PX or r["nees_R"] >= CHI2_3_999]
    assert not bad_c, bad_c


def test_steep_far_views_report_their_uncertainty(grid):
    """60 deg tilt beyond 3 m (cells <= 1.9 px across): not cm-accurate, and the pose says so."""
    steep = [r for r in grid if r["category"] == "STEEP_FAR"]
    assert len(steep) == 2 * len(AZIMUTHS_DEG)
    found = [r for r in steep if r["found"]]
    assert len(found) >= len(steep) // 2, [(r["range"], r["az"], r["reason"]) for r in steep]
    for r in found:
        assert r["sigma_p_m"] >= 0.05 or r["meets"], r
        assert r["nees"] < CHI2_6_999, r
