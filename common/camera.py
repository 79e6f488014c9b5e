"""Pinhole camera and visibility test (numpy). Camera frame C as OpenCV: x right, y down, z forward."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import CameraConfig


def project_point(p_in_C: np.ndarray, fx_px: float, fy_px: float) -> tuple[float, float]:
    """(u_I, v_I) in px from the principal point of a point p_in_C (3,) in m (z > 0 assumed)."""
    return fx_px * p_in_C[0] / p_in_C[2], fy_px * p_in_C[1] / p_in_C[2]


@dataclass(frozen=True)
class Camera:
    fx_px: float
    fy_px: float
    u_max_px: float
    v_max_px: float
    z_min_m: float

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> "Camera":
        return cls(cfg.fx_px, cfg.fy_px, cfg.u_max_px, cfg.v_max_px, cfg.z_min_m)

    def project(self, p_in_C: np.ndarray) -> tuple[float, float]:
        return project_point(p_in_C, self.fx_px, self.fy_px)

    def is_visible(self, p_in_C: np.ndarray) -> bool:
        """In front (depth >= z_min) and inside the image."""
        if p_in_C[2] < self.z_min_m:
            return False
        u, v = self.project(p_in_C)
        return abs(u) <= self.u_max_px and abs(v) <= self.v_max_px


# --------------------------------------------------------------------------------------------
# Calibration (intrinsics + lens distortion), as OpenCV's calibration tools write it
# --------------------------------------------------------------------------------------------

DISTORTION_LENGTHS = (4, 5, 8, 12, 14)
"""Lengths of an OpenCV distortion vector: (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]])."""

DEFAULT_CALIBRATION = "calibration/sim_camera.yaml"


class CalibrationError(ValueError):
    """A calibration file that cannot be used (one line naming the file and the field)."""


@dataclass(frozen=True)
class CameraCalibration:
    """Intrinsics of a camera with OpenCV's lens model.

    K (3, 3): camera matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] in px (OpenCV pixel coordinates:
    pixel centres at integers, (0, 0) the centre of the top-left pixel); dist (n,): OpenCV
    distortion coefficients (k1, k2, p1, p2[, k3, ...]), n in DISTORTION_LENGTHS; width_px,
    height_px: the image size the calibration holds for. Camera frame C: x right, y down, z along
    the optical axis.
    """

    K: np.ndarray
    dist: np.ndarray
    width_px: int
    height_px: int

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        dist = np.array(self.dist, dtype=np.float64).ravel()
        if dist.size == 0:
            dist = np.zeros(5)
        problem = _calibration_problem(K, dist, self.width_px, self.height_px)
        if problem:
            raise CalibrationError(problem)
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "width_px", int(self.width_px))
        object.__setattr__(self, "height_px", int(self.height_px))

    @property
    def fx_px(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy_px(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx_px(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy_px(self) -> float:
        return float(self.K[1, 2])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in px, OpenCV's order."""
        return self.width_px, self.height_px

    @classmethod
    def from_camera_config(cls, cfg: CameraConfig, dist=None) -> "CameraCalibration":
        """The simulated camera of a ``CameraConfig``: fx, fy from the fields of view, the principal
        point at the image centre ((W - 1)/2, (H - 1)/2 in OpenCV pixel coordinates), no skew;
        ``dist`` the distortion (default none)."""
        K = np.array([[cfg.fx_px, 0.0, (cfg.width_px - 1) / 2.0],
                      [0.0, cfg.fy_px, (cfg.height_px - 1) / 2.0],
                      [0.0, 0.0, 1.0]])
        return cls(K, np.zeros(5) if dist is None else np.asarray(dist, float), cfg.width_px, cfg.height_px)

    def with_distortion(self, dist) -> "CameraCalibration":
        return CameraCalibration(self.K, np.asarray(dist, float), self.width_px, self.height_px)

    def project_px(self, p_in_C: np.ndarray) -> np.ndarray:
        """(n, 2) distorted pixel coordinates of points p_in_C (n, 3) in m (z > 0 assumed)."""
        import cv2

        pts = np.asarray(p_in_C, dtype=np.float64).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(-1, 2)

    def undistort_px(self, uv_px: np.ndarray) -> np.ndarray:
        """(n, 2) undistorted pinhole pixel coordinates (same K) of distorted pixels uv_px (n, 2)."""
        import cv2

        pts = np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist):
            return pts.reshape(-1, 2).copy()
        out = cv2.undistortPoints(pts, self.K, self.dist, R=None, P=self.K, criteria=_UNDISTORT_CRITERIA)
        return out.reshape(-1, 2)

    def undistort_normalized(self, uv_px: np.ndarray) -> np.ndarray:
        """(n, 2) normalized image coordinates (x/z, y/z in C) of distorted pixels uv_px (n, 2)."""
        import cv2

        pts = np.asarray(uv_px, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(pts, self.K, self.dist, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)

    def distorted_to_pinhole_map(self) -> tuple[np.ndarray, np.ndarray]:
        """For ``cv2.remap``: (map_x, map_y), each (H, W) float32, the pinhole-image pixel (same K,
        no distortion) that every pixel of the distorted image sees. ``remap(pinhole, map_x, map_y,
        INTER_LINEAR)`` turns an ideal pinhole render into the image this lens gives."""
        u, v = np.meshgrid(np.arange(self.width_px, dtype=np.float64), np.arange(self.height_px, dtype=np.float64))
        pin = self.undistort_px(np.stack([u.ravel(), v.ravel()], axis=1))
        return (pin[:, 0].reshape(u.shape).astype(np.float32), pin[:, 1].reshape(u.shape).astype(np.float32))


_UNDISTORT_CRITERIA = (3, 50, 1e-10)
"""cv2.TERM_CRITERIA_COUNT | EPS, 50 iterations, 1e-10 px: OpenCV's default stops after 5
iterations, which leaves a visible error towards the corners of a wide-angle image."""


def _calibration_problem(K: np.ndarray, dist: np.ndarray, width_px, height_px) -> str:
    """'' when the calibration is usable, else what is wrong (field named)."""
    if K.shape != (3, 3):
        return f"field 'camera_matrix': expected 3x3, got {'x'.join(map(str, K.shape))}"
    if not np.all(np.isfinite(K)):
        return "field 'camera_matrix': non-finite value"
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return f"field 'camera_matrix': fx and fy must be > 0, got {K[0, 0]:g}, {K[1, 1]:g}"
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
        return "field 'camera_matrix': last row must be [0, 0, 1] and K[1, 0] must be 0"
    if dist.size not in DISTORTION_LENGTHS:
        return f"field 'distortion_coefficients': expected {DISTORTION_LENGTHS} values, got {dist.size}"
    if not np.all(np.isfinite(dist)):
        return "field 'distortion_coefficients': non-finite value"
    for name, v in (("image_width", width_px), ("image_height", height_px)):
        if isinstance(v, bool) or not float(v).is_integer() or not 0 < v <= 100000:
            return f"field '{name}': expected a positive integer, got {v!r}"
    return ""


def _read_numbers(fs, name: str, source: str) -> np.ndarray:
    node = fs.getNode(name)
    if node.empty():
        raise CalibrationError(f"calibration {source}: field '{name}' missing")
    try:
        if node.isSeq():
            vals = [node.at(i).real() for i in range(node.size())]
            if not all(node.at(i).isReal() or node.at(i).isInt() for i in range(node.size())):
                raise ValueError
            return np.array(vals, dtype=np.float64)
        if node.isInt() or node.isReal():
            return np.array([node.real()])
        m = node.mat()
    except Exception:  # noqa: BLE001 - cv2.error / SystemError on a malformed node
        m = None
    if m is None:
        raise CalibrationError(f"calibration {source}: field '{name}' is not a matrix of numbers")
    return np.asarray(m, dtype=np.float64)


def load_calibration(path) -> CameraCalibration:
    """Read an OpenCV calibration file (``cv2.FileStorage`` YAML/XML/JSON with ``camera_matrix``,
    ``distortion_coefficients``, ``image_width``, ``image_height``; other fields are ignored).
    A path as given, or under ``configs/``. CalibrationError (one line) when it does not parse,
    lacks a field or holds an unusable value."""
    import cv2

    from common.config import ConfigError, resolve_config_path

    try:
        p = resolve_config_path(path, what="calibration file")
    except ConfigError as err:
        raise CalibrationError(str(err)) from None
    source = str(p)
    if not p.is_file():
        raise CalibrationError(f"calibration {source}: not a file")
    try:
        fs = cv2.FileStorage(source, cv2.FILE_STORAGE_READ)
        ok = fs.isOpened()
    except Exception as err:  # noqa: BLE001 - cv2 raises SystemError wrapping cv2.error
        cause = err.__cause__ or err
        detail = str(cause).strip().splitlines()[-1] if str(cause).strip() else type(cause).__name__
        raise CalibrationError(f"calibration {source}: does not parse ({detail[:160]})") from None
    if not ok:
        raise CalibrationError(f"calibration {source}: does not parse (not a FileStorage file)")
    try:
        K = _read_numbers(fs, "camera_matrix", source)
        dist = _read_numbers(fs, "distortion_coefficients", source).ravel()
        w = _read_numbers(fs, "image_width", source)
        h = _read_numbers(fs, "image_height", source)
    finally:
        fs.release()
    for name, v in (("image_width", w), ("image_height", h)):
        if v.size != 1 or not np.isfinite(v[0]):
            raise CalibrationError(f"calibration {source}: field '{name}': expected one number")
    problem = _calibration_problem(K, dist, float(w[0]), float(h[0]))
    if problem:
        raise CalibrationError(f"calibration {source}: {problem}")
    return CameraCalibration(K, dist, int(w[0]), int(h[0]))


def save_calibration(calib: CameraCalibration, path, comment: str = "") -> None:
    """Write ``calib`` as OpenCV's calibration tools do (``cv2.FileStorage``; the extension picks
    YAML / XML / JSON); ``comment`` lines go to the top of a YAML file."""
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        for line in comment.splitlines():
            fs.writeComment(line)
        fs.write("image_width", int(calib.width_px))
        fs.write("image_height", int(calib.height_px))
        fs.write("camera_matrix", np.asarray(calib.K, np.float64))
        fs.write("distortion_coefficients", np.asarray(calib.dist, np.float64).reshape(1, -1))
    finally:
        fs.release()
