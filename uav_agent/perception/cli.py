"""``copa tags bundle | detect``: print the bundle at scale; find it in a photo.

Registered by ``experiments.cli`` (``register(subparsers)``). Bad input (a file that does not
load, an image of another size than the calibration's, a calibration or bundle that does not
validate, a bad option value) gives one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from common import cliargs
from common.bundle import DEFAULT_BUNDLE, MAX_TOP_VIEW_PX, load_bundle, render_bundle_top_view, top_view_shape
from common.camera import DEFAULT_CALIBRATION, CalibrationError, load_calibration
from common.config import ConfigError


class UsageError(ValueError):
    """Bad input at the command line (one line, exit 2)."""


def register(sub: argparse._SubParsersAction) -> None:
    tags = sub.add_parser("tags", help="the AprilTag bundle: print it at scale, detect it in a photo")
    tsub = tags.add_subparsers(dest="tags_command", metavar="COMMAND")

    b = tsub.add_parser("bundle", help="render the bundle's top view to print at scale (PNG)",
                        description="Image centre = N's origin, right = +x_N, up = +y_N, white outside the "
                                    "tags; the image spans the tags' quiet zones plus --margin-m.")
    b.add_argument("--out", type=cliargs.output_file, required=True, help="image file to write (.png)")
    b.add_argument("--px-per-m", type=cliargs.positive_float, required=True,
                   help="scale in pixels per metre (e.g. 11811 = 300 dpi); no default")
    b.add_argument("--bundle", type=cliargs.config_file, default=DEFAULT_BUNDLE,
                   help=f"bundle layout YAML (default: configs/{DEFAULT_BUNDLE})")
    b.add_argument("--margin-m", type=cliargs.nonneg_float, default=0.0,
                   help="extra white border around the quiet zones, m (default 0)")
    b.set_defaults(func=_bundle)

    d = tsub.add_parser("detect", help="detect the bundle in an image; print its pose in the camera")
    d.add_argument("--image", type=cliargs.existing_file, required=True, help="image file (any format OpenCV reads)")
    d.add_argument("--calib", type=cliargs.config_file, default=DEFAULT_CALIBRATION,
                   help=f"OpenCV calibration file (cv2.FileStorage; default: configs/{DEFAULT_CALIBRATION})")
    d.add_argument("--bundle", type=cliargs.config_file, default=None,
                   help="bundle layout YAML (default: the perception config's, configs/bundle.yaml)")
    d.add_argument("--config", type=cliargs.config_file, default="perception.yaml",
                   help="perception config: detector and pose parameters (default: configs/perception.yaml)")
    d.add_argument("--json", action="store_true",
                   help="print exactly one JSON object on stdout: detected, p_N_in_C_m (m), q_C_N_wxyz, "
                        "tag_ids, reprojection_error_px (null when not detected)")
    d.set_defaults(func=_detect)
    tags.set_defaults(func=lambda a: (tags.print_help(sys.stderr), 2)[1])


def _quiet_opencv() -> None:
    """OpenCV logs warnings (e.g. on unreadable files) to stderr; the CLI reports its own lines."""
    import cv2

    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    except AttributeError:  # pragma: no cover - older bindings
        pass


def _fail(message: str) -> int:
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def _bundle(args) -> int:
    import cv2

    _quiet_opencv()
    try:
        if not (math.isfinite(args.px_per_m) and args.px_per_m > 0):
            raise UsageError(f"--px-per-m must be a finite number > 0, got {args.px_per_m}")
        if not (math.isfinite(args.margin_m) and args.margin_m >= 0):
            raise UsageError(f"--margin-m must be a finite number >= 0, got {args.margin_m}")
        bundle = load_bundle(args.bundle)
        h, w = top_view_shape(bundle, args.px_per_m, args.margin_m)
        if max(h, w) > MAX_TOP_VIEW_PX:
            raise UsageError(f"--px-per-m {args.px_per_m:g} gives a {w}x{h} px image (at most {MAX_TOP_VIEW_PX} px)")
        if not args.out.parent.is_dir():
            raise UsageError(f"--out: folder {args.out.parent} does not exist")
        img = render_bundle_top_view(bundle, args.px_per_m, args.margin_m)
        try:
            ok = cv2.imwrite(str(args.out), img)
        except cv2.error:
            ok = False
        if not ok:
            raise UsageError(f"--out: cannot write {args.out} (use a .png file name)")
    except (UsageError, ConfigError, ValueError) as err:
        return _fail(str(err))
    k = args.px_per_m
    print(f"wrote {args.out}: {w} x {h} px = {w / k:.4f} x {h / k:.4f} m at {k:g} px/m ({k * 0.0254:.1f} dpi); "
          "print at 100 % scale")
    for t in bundle.tags:
        print(f"  tag {t.id}: side {t.side_m:g} m = {t.side_m * k:.1f} px, centre ({t.center_in_N_m[0]:g}, "
              f"{t.center_in_N_m[1]:g}) m, yaw {t.yaw_deg:g} deg")
    return 0


def _load_image(path: Path) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise UsageError(f"--image: no such file: {path}")
    try:
        data = np.fromfile(str(path), dtype=np.uint8)
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    except (OSError, cv2.error):
        img = None
    if img is None:
        raise UsageError(f"--image: {path} does not load as an image")
    if img.dtype != np.uint8:
        raise UsageError(f"--image: {path} is {img.dtype}, expected 8-bit")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def detection_json(detection) -> dict:
    """The ``copa tags detect --json`` object of a ``Detection``."""
    from common.rotations import rot_to_quat

    pose = detection.pose
    if pose is None:
        return {"detected": False, "p_N_in_C_m": None, "q_C_N_wxyz": None, "tag_ids": None,
                "reprojection_error_px": None}
    return {"detected": True, "p_N_in_C_m": [float(x) for x in pose.p_N_in_C],
            "q_C_N_wxyz": [float(x) for x in rot_to_quat(pose.R_C_N)], "tag_ids": [int(i) for i in pose.tag_ids],
            "reprojection_error_px": float(pose.reprojection_error_px)}


def _detect(args) -> int:
    from uav_agent.perception.config import load_perception_config
    from uav_agent.perception.detector import BundleDetector, frame_problem

    _quiet_opencv()
    try:
        cfg = load_perception_config(args.config)
        calib = load_calibration(args.calib)
        bundle = load_bundle(args.bundle or cfg.bundle)
        image = _load_image(args.image)
        problem = frame_problem(image, calib.width_px, calib.height_px)
        if problem:
            raise UsageError(f"--image: {args.image}: {problem} ({args.calib})")
    except (UsageError, ConfigError, CalibrationError, ValueError) as err:
        return _fail(str(err))
    detection = BundleDetector(bundle, calib, cfg).detect_image(image)
    out = detection_json(detection)
    if args.json:
        print(json.dumps(out))
        if not out["detected"]:
            print(f"no pose: {detection.reason} (tags seen: {sorted(detection.corners_px) or 'none'})", file=sys.stderr)
        return 0
    if not out["detected"]:
        print(f"no pose: {detection.reason} (tags seen: {sorted(detection.corners_px) or 'none'})")
        return 0
    p, q = out["p_N_in_C_m"], out["q_C_N_wxyz"]
    print(f"bundle found: tags {out['tag_ids']}, reprojection error {out['reprojection_error_px']:.3f} px, "
          f"{detection.detect_ms:.1f} ms")
    print(f"  p_N_in_C = [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}] m (range {float(np.linalg.norm(p)):.3f} m)")
    print(f"  q_C_N (wxyz) = [{q[0]:.5f}, {q[1]:.5f}, {q[2]:.5f}, {q[3]:.5f}]")
    sd = np.sqrt(np.diag(detection.pose.cov))
    print(f"  1-sigma: rotation [{', '.join(f'{np.degrees(x):.2f}' for x in sd[:3])}] deg, "
          f"position [{', '.join(f'{x * 100:.2f}' for x in sd[3:])}] cm (in C)")
    return 0
