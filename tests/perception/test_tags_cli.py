"""``copa tags bundle | detect`` as subprocesses (``python -m experiments.cli``, cwd = repo root):
the printable bundle at scale, detection on a synthetic photo, and every bad input -> exit 2 with
one stderr line and no traceback."""

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

from common.camera import CameraCalibration, save_calibration

ROOT = Path(__file__).resolve().parents[2]


def copa(*args, timeout=120):
    env = dict(os.environ, PYTHONPATH=str(ROOT), RERUN_ANALYTICS="0")
    return subprocess.run([sys.executable, "-m", "experiments.cli", "tags", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_bundle_png_is_at_scale(tmp_path):
    out = tmp_path / "bundle.png"
    r = copa("bundle", "--out", out, "--px-per-m", 800)
    assert r.returncode == 0, r.stderr
    assert "500 x 500 px" in r.stdout and "tag 27: side 0.5 m = 400.0 px" in r.stdout
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert img.shape == (500, 500) and img.dtype == np.uint8  # 0.625 m (tag + quiet zone) at 800 px/m
    # the outer tag's black border, measured on a row through it: 0.5 m * 800 px/m = 400 px
    black = np.flatnonzero(img[250 + 180] < 128)
    assert black.max() - black.min() + 1 == 400
    assert img[0].min() == 255 and img[:, -1].min() == 255
    # with a margin the image grows by 2 * margin * K and the tag stays centred
    r = copa("bundle", "--out", out, "--px-per-m", 800, "--margin-m", 0.05)
    assert r.returncode == 0 and cv2.imread(str(out), cv2.IMREAD_UNCHANGED).shape == (580, 580)


def test_detect_json_on_a_synthetic_photo(tmp_path, view, rot_err_deg):
    img, R, p = view(2.0, 25, 30, 10, 60, noise=2.0)
    photo = tmp_path / "photo.png"
    cv2.imwrite(str(photo), cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    r = copa("detect", "--image", photo, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)  # exactly one JSON object
    assert set(out) == {"detected", "p_N_in_C_m", "q_C_N_wxyz", "tag_ids", "reprojection_error_px"}
    assert out["detected"] is True and out["tag_ids"] == [27]
    assert np.linalg.norm(np.array(out["p_N_in_C_m"]) - p) < 0.01
    from common.rotations import quat_to_rot

    q = np.array(out["q_C_N_wxyz"])
    assert abs(np.linalg.norm(q) - 1) < 1e-9 and rot_err_deg(quat_to_rot(q), R) < 1.0
    assert 0 <= out["reprojection_error_px"] < 0.5
    r = copa("detect", "--image", photo)  # human-readable
    assert r.returncode == 0 and "p_N_in_C" in r.stdout


def test_detect_json_when_not_detected(tmp_path):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    r = copa("detect", "--image", blank, "--json")
    assert r.returncode == 0
    assert json.loads(r.stdout) == {"detected": False, "p_N_in_C_m": None, "q_C_N_wxyz": None, "tag_ids": None,
                                    "reprojection_error_px": None}
    assert "no_tags" in r.stderr


def _bad_inputs(tmp_path):
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.full((480, 640), 128, np.uint8))
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((240, 320), 128, np.uint8))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG but not really")
    calib_bad = tmp_path / "calib_bad.yaml"
    calib_bad.write_text("camera_matrix: [1, 2\n")
    calib_nofield = tmp_path / "calib_nofield.yaml"
    save_calibration(CameraCalibration(np.diag([300.0, 300.0, 1.0]), np.zeros(5), 640, 480), calib_nofield)
    calib_nofield.write_text(calib_nofield.read_text().replace("camera_matrix", "camera_matrixx"))
    dup = tmp_path / "dup.yaml"
    dup.write_text("family: tag36h11\ntags:\n  - {id: 1, side_m: 0.2}\n  - {id: 1, side_m: 0.2, center_in_N_m: [1, 0]}\n")
    overlap = tmp_path / "overlap.yaml"
    overlap.write_text("family: tag36h11\ntags:\n  - {id: 1, side_m: 0.2}\n  - {id: 2, side_m: 0.2, center_in_N_m: [0.1, 0]}\n")
    return {
        "image does not load": (["detect", "--image", junk], "does not load"),
        "no such image": (["detect", "--image", tmp_path / "missing.png"], "no such file"),
        "frame size": (["detect", "--image", small], "size 320x240, calibration 640x480"),
        "calibration does not parse": (["detect", "--image", good, "--calib", calib_bad], "does not parse"),
        "calibration lacks a field": (["detect", "--image", good, "--calib", calib_nofield], "camera_matrix' missing"),
        "calibration missing": (["detect", "--image", good, "--calib", tmp_path / "nope.yaml"], "no such file"),
        "duplicate ids": (["detect", "--image", good, "--bundle", dup], "duplicate tag id 1"),
        "overlapping tags": (["detect", "--image", good, "--bundle", overlap], "tags 1 and 2 overlap"),
        "bundle png duplicate ids": (["bundle", "--out", tmp_path / "b.png", "--px-per-m", 100, "--bundle", dup],
                                     "duplicate"),
        "bad scale": (["bundle", "--out", tmp_path / "b.png", "--px-per-m", -5], "--px-per-m"),
        "nan scale": (["bundle", "--out", tmp_path / "b.png", "--px-per-m", "nan"], "--px-per-m"),
        "huge scale": (["bundle", "--out", tmp_path / "b.png", "--px-per-m", 1e7], "at most"),
        "no output folder": (["bundle", "--out", tmp_path / "no" / "b.png", "--px-per-m", 100], "does not exist"),
        "bad extension": (["bundle", "--out", tmp_path / "b.unknownext", "--px-per-m", 100], "cannot write"),
    }


def test_every_bad_input_is_one_line_and_exit_2(tmp_path):
    failures = []
    for name, (args, words) in _bad_inputs(tmp_path).items():
        r = copa(*args)
        # one error line (argparse prints its usage lines before the option's error)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith(("usage:", " "))]
        ok = r.returncode == 2 and len(lines) == 1 and words in lines[0] and "Traceback" not in r.stderr \
            and r.stdout == ""
        if not ok:
            failures.append((name, r.returncode, r.stderr[-300:], r.stdout[-200:]))
    assert not failures, failures


def test_help_texts_give_units_and_defaults():
    r = copa("bundle", "--help")
    text = " ".join(r.stdout.split())
    assert r.returncode == 0 and "pixels per metre" in text and "m (default 0)" in text
    r = copa("detect", "--help")
    assert r.returncode == 0 and "default: configs/calibration/sim_camera.yaml" in " ".join(r.stdout.split())
