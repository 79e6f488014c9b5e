"""The UAV agent's telemetry: what the pipeline and the node log to Rerun (``common.telemetry``).

``UAVTelemetry(tele, camera, gimbal)`` takes plain numpy arrays and numbers (it imports nothing
of the pipeline). Each method is cheap on the caller's side (a rate check, small copies, a queue
put); the Rerun work runs on the telemetry thread. ``stamp_s``: s on the pipeline's clock (see
``common.telemetry``). Frames: N (UGV, z up), B (body FLU), C (camera, OpenCV). Quaternions wxyz.

    camera(stamp_s, image, corners_px, target_uv_px=None)       image_hz
        image (H, W) uint8 mono8 or (H, W, 3) uint8 bgr8; corners_px {tag id: (4, 2) px, TL TR
        BR BL, image pixels (Detection.corners_px)}; target_uv_px (u_I, v_I) px from the
        principal point (BundlePose.uv_px) or None (not seen).
    estimate(stamp_s, x)                                        scene_hz (3-D) + series_hz
        x (13,): the estimator's relative state [p_B_in_N, v_B_in_N, q_N_B, u_I, v_I, theta]
        (common.model layout): UAV pose + camera frustum in N, u_I / v_I, gimbal angle and body
        pitch (deg), the estimate's marker in the image.
    estimator_std(stamp_s, pos_std_m, att_std_rad)              health_hz
        (3,) m and (3,) rad: 1-sigma of position (x, y, z in N) and attitude (roll, pitch, yaw
        error); e.g. sqrt(diag(P)) of the filter's covariance.
    reference(stamp_s, p_ref_in_N)                              path_hz
        (K, 3) m: the reference trajectory (e.g. the MPC's x_ref[:, 0:3], or a whole period).
    plan(stamp_s, x_plan)                                       path_hz
        (H+1, >=3): the MPC's predicted states (MPCSolution.x); columns 0:3 = p_B_in_N.
    target_motion(stamp_s, v_x, a_x, omega_z, forecast_a_x, forecast_omega_z, dt_s)   series_hz
        the latest UGV motion received (m/s, m/s^2, rad/s; NaN if none) and the forecast Psi
        the MPC got: forecast_a_x (H,) m/s^2, forecast_omega_z (H,) rad/s, step dt_s (s)
        (``split_target_motion`` takes them out of a (H, 6) Psi). Logs the measured values,
        the forecast's first step (at stamp_s) and its value 1 s ahead, drawn at the time it
        forecasts (stamp_s + 1 s) so it overlays the measurement when it is right; and, at
        path_hz, the UGV's forecast path in N (``ugv_forecast_path``).
    mpc(stamp_s, solve_ms, iterations, osqp_status, status)    series_hz
        MPC step time (ms), OSQP iterations, OSQP's status string, the controller's status
        ('ok', 'fallback_shift', ...); a change of the controller's status is a StateChange lane
        (``uav/mpc_status``) and a text-log entry with OSQP's status at that step.
    link_ages(stamp_s, ages_s)                                  health_hz
        {input name: age of its newest sample (s)} (the node: 'camera', 'ugv_motion', 'attitude').
    mode(stamp_s, mode, reason='')                              on change
        the node's state ('nominal' -> 'degraded' -> 'failsafe', ...): a StateChange lane and
        a text-log entry (WARN for degraded, ERROR for failsafe).
    text(stamp_s, text, level='INFO')                           every call

Body pitch: the pitch of the ZYX (yaw-pitch-roll) decomposition of R_N_B, a rotation about
+y_B (left), so positive = nose down — the sense in which a positive gimbal angle tilts the
optical axis forward (θ = 0 looks straight down), so the two add up on one plot.
"""

from __future__ import annotations

import math
import time
from typing import Mapping, Sequence

import numpy as np

from common import telemetry as T
from common.config import CameraConfig, GimbalConfig
from common.rotations import R_C_B, quat_to_rot, quat_wxyz_to_xyzw
from common.telemetry import Telemetry, log_scalars, log_series_styles, text_event

NX = 13  # common.model's state size (kept literal: telemetry must not build the CasADi model)
MODE_LEVELS = {"nominal": "INFO", "degraded": "WARN", "failsafe": "ERROR"}
MODE_COLORS = {"nominal": (44, 160, 44), "degraded": (255, 165, 0), "failsafe": (214, 39, 40)}
FORECAST_AHEAD_S = 1.0

# image overlay geometry (px) and 3-D sizes (m)
CENTRE_CROSS_PX = 20.0
TARGET_RADIUS_PX = 6.0
BODY_HALF_SIZE_M = (0.25, 0.25, 0.06)
UGV_HALF_SIZE_M = (0.40, 0.30, 0.15)
AXIS_LENGTH_M = 0.4
FRUSTUM_DEPTH_M = 0.5


def ugv_forecast_path(v_x_m_s: float, a_x_m_s2: np.ndarray, omega_z_rad_s: np.ndarray, dt_s: float) -> np.ndarray:
    """The UGV's forecast path in today's N: (H+1, 3) m from N's origin, heading +x_N, speed
    v_x (m/s), integrating a_x (H,) m/s^2 and omega_z (H,) rad/s held over each step dt_s (s)
    (unicycle; mid-point speed and heading per step; z = 0)."""
    a = np.asarray(a_x_m_s2, dtype=float).reshape(-1)
    w = np.asarray(omega_z_rad_s, dtype=float).reshape(-1)
    if a.shape != w.shape:
        raise ValueError(f"a_x {a.shape} and omega_z {w.shape} differ in length")
    n = a.size
    v = v_x_m_s + np.concatenate([[0.0], np.cumsum(a * dt_s)])  # (H+1,) speed at step starts
    yaw = np.concatenate([[0.0], np.cumsum(w * dt_s)])
    v_mid = 0.5 * (v[:-1] + v[1:])
    yaw_mid = 0.5 * (yaw[:-1] + yaw[1:])
    out = np.zeros((n + 1, 3))
    out[1:, 0] = np.cumsum(v_mid * np.cos(yaw_mid) * dt_s)
    out[1:, 1] = np.cumsum(v_mid * np.sin(yaw_mid) * dt_s)
    return out


def split_target_motion(psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a_x (H,), omega_z (H,)) from Psi (H, 6) = [a_N (a_x, v_x omega_z, 0), Omega_N (0, 0, omega_z)]."""
    psi = np.asarray(psi, dtype=float)
    if psi.ndim != 2 or psi.shape[1] != 6:
        raise ValueError(f"Psi must be (H, 6), got {psi.shape}")
    return psi[:, 0].copy(), psi[:, 5].copy()


def body_pitch_rad(q_N_B: np.ndarray) -> float:
    """Pitch (rad) of R_N_B's ZYX decomposition: about +y_B, positive nose down (FLU)."""
    R = quat_to_rot(np.asarray(q_N_B, dtype=float) / np.linalg.norm(q_N_B))
    return float(math.asin(max(-1.0, min(1.0, -R[2, 0]))))


def _closed_quads(corners: list[np.ndarray]) -> list[np.ndarray]:
    return [np.vstack([c, c[:1]]) for c in corners]


# -- functions run on the telemetry thread ------------------------------------------------------


def _log_statics(rec, cam: CameraConfig, gimbal: GimbalConfig) -> None:
    import rerun as rr

    cx, cy = cam.width_px / 2.0, cam.height_px / 2.0
    d = CENTRE_CROSS_PX
    # the image's pinhole (its resolution bounds the camera view); the principal point is the centre
    rec.log(T.UAV_CAMERA, rr.Pinhole(focal_length=[cam.fx_px, cam.fy_px], width=cam.width_px,
                                     height=cam.height_px, camera_xyz=rr.ViewCoordinates.RDF), static=True)
    rec.log(T.UAV_IMAGE_CENTRE, rr.LineStrips2D([[[cx - d, cy], [cx + d, cy]], [[cx, cy - d], [cx, cy + d]]],
                                                colors=[(255, 255, 0)], radii=1.0, draw_order=20.0), static=True)
    rec.log(T.UAV_SCENE_UGV, rr.Boxes3D(half_sizes=[UGV_HALF_SIZE_M], centers=[[0.0, 0.0, -UGV_HALF_SIZE_M[2]]],
                                        colors=[T.COLOR_UGV], labels=["UGV (N)"]),
            rr.TransformAxes3D(AXIS_LENGTH_M), static=True)
    rec.log(T.UAV_SCENE_BODY, rr.Boxes3D(half_sizes=[BODY_HALF_SIZE_M], colors=[T.COLOR_UAV], labels=["UAV"]),
            rr.TransformAxes3D(AXIS_LENGTH_M), static=True)
    rec.log(T.UAV_SCENE_CAMERA, rr.Pinhole(focal_length=[cam.fx_px, cam.fy_px], width=cam.width_px,
                                           height=cam.height_px, camera_xyz=rr.ViewCoordinates.RDF,
                                           image_plane_distance=FRUSTUM_DEPTH_M), static=True)
    rec.log(T.UAV_MODE, rr.StateConfiguration(values=list(MODE_COLORS), labels=list(MODE_COLORS),
                                              colors=list(MODE_COLORS.values())), static=True)
    log_series_styles(rec, [
        (f"{T.UAV_SERIES_IMAGE}/u_I_px", "u_I", T.COLOR_ESTIMATE),
        (f"{T.UAV_SERIES_IMAGE}/v_I_px", "v_I", T.COLOR_ALT),
        (f"{T.UAV_SERIES_ATTITUDE}/gimbal_angle_deg", "gimbal θ", T.COLOR_ESTIMATE),
        (f"{T.UAV_SERIES_ATTITUDE}/body_pitch_deg", "body pitch", T.COLOR_ALT),
        (f"{T.UAV_SERIES_A_X}/measured", "measured", T.COLOR_MEASURED),
        (f"{T.UAV_SERIES_A_X}/forecast_first", "forecast, step 0", T.COLOR_FORECAST),
        (f"{T.UAV_SERIES_A_X}/forecast_1s", "forecast made 1 s before", T.COLOR_FORECAST_AHEAD),
        (f"{T.UAV_SERIES_OMEGA_Z}/measured", "measured", T.COLOR_MEASURED),
        (f"{T.UAV_SERIES_OMEGA_Z}/forecast_first", "forecast, step 0", T.COLOR_FORECAST),
        (f"{T.UAV_SERIES_OMEGA_Z}/forecast_1s", "forecast made 1 s before", T.COLOR_FORECAST_AHEAD),
        (T.UAV_SERIES_MPC_TIME, "step", T.COLOR_ESTIMATE),
        (f"{T.UAV_SERIES_MPC_QP}/iterations", "iterations", T.COLOR_ESTIMATE),
        (f"{T.UAV_SERIES_ESTIMATOR}/pos_std_m/x", "σ x (m)", (31, 119, 180)),
        (f"{T.UAV_SERIES_ESTIMATOR}/pos_std_m/y", "σ y (m)", (44, 160, 44)),
        (f"{T.UAV_SERIES_ESTIMATOR}/pos_std_m/z", "σ z (m)", (148, 103, 189)),
        (f"{T.UAV_SERIES_ESTIMATOR}/att_std_deg/roll", "σ roll (deg)", (255, 127, 14)),
        (f"{T.UAV_SERIES_ESTIMATOR}/att_std_deg/pitch", "σ pitch (deg)", (214, 39, 40)),
        (f"{T.UAV_SERIES_ESTIMATOR}/att_std_deg/yaw", "σ yaw (deg)", (140, 86, 75)),
    ])


def _log_camera(rec, image: np.ndarray, ids: list[int], quads: list[np.ndarray], target_px, jpeg_quality) -> None:
    import rerun as rr

    rec.log(T.UAV_IMAGE, _image_archetype(image, jpeg_quality))
    if quads:
        rec.log(T.UAV_TAGS, rr.LineStrips2D(_closed_quads(quads), labels=[str(i) for i in ids],
                                            colors=[(0, 255, 0)], radii=1.5, draw_order=10.0,
                                            show_labels=True))
    else:
        rec.log(T.UAV_TAGS, rr.Clear(recursive=False))
    if target_px is not None:
        rec.log(T.UAV_TARGET_PX, rr.Points2D([target_px], radii=TARGET_RADIUS_PX, colors=[(255, 0, 255)],
                                             labels=["target"], draw_order=30.0))
    else:
        rec.log(T.UAV_TARGET_PX, rr.Clear(recursive=False))


def _image_archetype(image: np.ndarray, jpeg_quality: int | None):
    import rerun as rr

    if jpeg_quality is not None:
        try:
            import cv2

            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            if ok:
                return rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg")
        except ImportError:
            pass
    return rr.Image(image, color_model="BGR" if image.ndim == 3 else "L")


def _log_scene(rec, x: np.ndarray, p_C_in_B: tuple[float, float, float]) -> None:
    import rerun as rr

    rec.log(T.UAV_SCENE_BODY, rr.Transform3D(translation=x[0:3], quaternion=quat_wxyz_to_xyzw(x[6:10])))
    rec.log(T.UAV_SCENE_CAMERA, rr.Transform3D(translation=p_C_in_B, mat3x3=R_C_B(float(x[12])).T))


def _log_estimate_series(rec, x: np.ndarray) -> None:
    log_scalars(rec, [
        (f"{T.UAV_SERIES_IMAGE}/u_I_px", x[10]),
        (f"{T.UAV_SERIES_IMAGE}/v_I_px", x[11]),
        (f"{T.UAV_SERIES_ATTITUDE}/gimbal_angle_deg", math.degrees(x[12])),
        (f"{T.UAV_SERIES_ATTITUDE}/body_pitch_deg", math.degrees(body_pitch_rad(x[6:10]))),
    ])


def _log_estimate_px(rec, target_px) -> None:
    import rerun as rr

    rec.log(T.UAV_ESTIMATE_PX, rr.Points2D([target_px], radii=TARGET_RADIUS_PX * 0.6, colors=[(0, 200, 255)],
                                           labels=["estimate"], draw_order=25.0))


def _log_strip(rec, path: str, points: np.ndarray, color, with_points: bool = False) -> None:
    import rerun as rr

    rec.log(path, rr.LineStrips3D([points], colors=[color], radii=0.015))
    if with_points:
        rec.log(path, rr.Points3D(points, colors=[color], radii=0.03))


def _log_forecast_path(rec, v_x: float, a_x: np.ndarray, omega_z: np.ndarray, dt_s: float) -> None:
    _log_strip(rec, T.UAV_SCENE_UGV_FORECAST, ugv_forecast_path(v_x, a_x, omega_z, dt_s), T.COLOR_UGV)


def _log_state(rec, path: str, state: str) -> None:
    import rerun as rr

    rec.log(path, rr.StateChange(state=state))


def _log_mode(rec, mode: str, text: str, level: str) -> None:
    import rerun as rr

    _log_state(rec, T.UAV_MODE, mode)
    rec.log(T.UAV_LOG, rr.TextLog(text, level=level))


class UAVTelemetry:
    """The UAV agent's logger (see the module docstring for each method's arguments)."""

    def __init__(self, tele: Telemetry, camera: CameraConfig, gimbal: GimbalConfig):
        self.tele = tele
        self.camera_cfg = camera
        self.p_C_in_B = tuple(float(v) for v in gimbal.p_C_in_B_m)
        self._centre = (camera.width_px / 2.0, camera.height_px / 2.0)
        self._jpeg = tele.cfg.image_jpeg_quality
        self._mode: str | None = None
        self._status: str | None = None  # the controller status last logged
        self._ahead_index: dict[float, int] = {}
        if tele.enabled:
            tele.static("uav.statics", _log_statics, camera, gimbal)

    # -- camera --------------------------------------------------------------------------

    def camera(self, stamp_s: float, image: np.ndarray, corners_px: Mapping[int, np.ndarray] | None = None,
               target_uv_px: tuple[float, float] | None = None) -> None:
        t = self.tele
        if not t.enabled:
            return
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or not (
                image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
            t.reject(f"camera image must be (H, W) or (H, W, 3) uint8, got "
                     f"{getattr(image, 'shape', None)} {getattr(image, 'dtype', type(image).__name__)}")
            return
        if not t.due("uav.camera", "image", stamp_s):
            return
        ids, quads = [], []
        for tag_id, c in (corners_px or {}).items():
            c = np.asarray(c, dtype=float)
            if c.shape != (4, 2) or not np.all(np.isfinite(c)):
                t.reject(f"tag {tag_id} corners must be finite (4, 2) px, got {c.shape}")
                continue
            ids.append(int(tag_id))
            quads.append(c)
        target = None
        if target_uv_px is not None and all(math.isfinite(v) for v in target_uv_px):
            target = (self._centre[0] + float(target_uv_px[0]), self._centre[1] + float(target_uv_px[1]))
        t.enqueue("uav.camera", stamp_s, _log_camera, image, ids, quads, target, self._jpeg)

    # -- estimate: 3-D pose, camera frustum, series ---------------------------------------

    def estimate(self, stamp_s: float, x: np.ndarray) -> None:
        t = self.tele
        if not t.enabled:
            return
        x = np.array(x, dtype=float).reshape(-1)
        if x.shape != (NX,) or not np.all(np.isfinite(x[:10])) or not np.isfinite(x[12]) \
                or np.linalg.norm(x[6:10]) < 1e-9:
            t.reject(f"estimate x must be a finite (13,) state with a unit quaternion, got {x.shape}")
            return
        if t.due("uav.scene", "scene", stamp_s):
            t.enqueue("uav.scene", stamp_s, _log_scene, x, self.p_C_in_B)
            if np.isfinite(x[10]) and np.isfinite(x[11]):
                t.enqueue("uav.estimate_px", stamp_s, _log_estimate_px,
                          (self._centre[0] + x[10], self._centre[1] + x[11]))
        t.submit("uav.estimate_series", "series", stamp_s, _log_estimate_series, x)

    def estimator_std(self, stamp_s: float, pos_std_m: np.ndarray, att_std_rad: np.ndarray) -> None:
        t = self.tele
        if not t.enabled or not t.due("uav.estimator", "health", stamp_s):
            return
        p = np.asarray(pos_std_m, dtype=float).reshape(-1)
        a = np.asarray(att_std_rad, dtype=float).reshape(-1)
        if p.shape != (3,) or a.shape != (3,):
            t.reject(f"estimator std must be (3,) and (3,), got {p.shape} {a.shape}")
            return
        base = T.UAV_SERIES_ESTIMATOR
        pairs = [(f"{base}/pos_std_m/{k}", float(v)) for k, v in zip("xyz", p)]
        pairs += [(f"{base}/att_std_deg/{k}", math.degrees(v)) for k, v in zip(("roll", "pitch", "yaw"), a)]
        t.enqueue("uav.estimator", stamp_s, log_scalars, pairs)

    # -- trajectories ----------------------------------------------------------------------

    def reference(self, stamp_s: float, p_ref_in_N: np.ndarray) -> None:
        self._path("uav.reference", T.UAV_SCENE_REFERENCE, stamp_s, p_ref_in_N, T.COLOR_REFERENCE, False)

    def plan(self, stamp_s: float, x_plan: np.ndarray) -> None:
        self._path("uav.plan", T.UAV_SCENE_PLAN, stamp_s, x_plan, T.COLOR_PLAN, True)

    def _path(self, stream: str, path: str, stamp_s: float, points: np.ndarray, color, with_points: bool) -> None:
        t = self.tele
        if not t.enabled or not t.due(stream, "path", stamp_s):
            return
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2 or pts.shape[1] < 3:
            t.reject(f"{stream} must be (K >= 2, >= 3), got {pts.shape}")
            return
        pts = np.array(pts[:, :3])
        if not np.all(np.isfinite(pts)):
            t.reject(f"{stream} holds non-finite points")
            return
        t.enqueue(stream, stamp_s, _log_strip, path, pts, color, with_points)

    # -- target motion: measured, forecast --------------------------------------------------

    def target_motion(self, stamp_s: float, v_x: float, a_x: float, omega_z: float,
                      forecast_a_x: np.ndarray, forecast_omega_z: np.ndarray, dt_s: float) -> None:
        t = self.tele
        if not t.enabled:
            return
        fa = np.asarray(forecast_a_x, dtype=float).reshape(-1)
        fw = np.asarray(forecast_omega_z, dtype=float).reshape(-1)
        if fa.size == 0 or fa.shape != fw.shape or not (dt_s > 0.0) or not (
                np.all(np.isfinite(fa)) and np.all(np.isfinite(fw))):
            t.reject(f"forecast must be two finite (H,) arrays and dt_s > 0, got {fa.shape} {fw.shape} {dt_s}")
            return
        if t.due("uav.target_motion", "series", stamp_s):
            k = min(fa.size - 1, int(round(FORECAST_AHEAD_S / dt_s)))
            t.enqueue("uav.target_motion", stamp_s, log_scalars, [
                (f"{T.UAV_SERIES_A_X}/measured", float(a_x)),
                (f"{T.UAV_SERIES_OMEGA_Z}/measured", float(omega_z)),
                (f"{T.UAV_SERIES_A_X}/forecast_first", float(fa[0])),
                (f"{T.UAV_SERIES_OMEGA_Z}/forecast_first", float(fw[0])),
            ])
            t.enqueue("uav.target_motion", stamp_s + k * dt_s, log_scalars, [
                (f"{T.UAV_SERIES_A_X}/forecast_1s", float(fa[k])),
                (f"{T.UAV_SERIES_OMEGA_Z}/forecast_1s", float(fw[k])),
            ])
        if math.isfinite(v_x) and t.due("uav.ugv_forecast", "path", stamp_s):
            t.enqueue("uav.ugv_forecast", stamp_s, _log_forecast_path, float(v_x), fa.copy(), fw.copy(), float(dt_s))

    # -- MPC, links, mode ------------------------------------------------------------------

    def mpc(self, stamp_s: float, solve_ms: float, iterations: int, osqp_status: str, status: str = "ok",
            disturbance_N_m_s2: Sequence[float] | None = None) -> None:
        """One MPC step: its time (ms), OSQP iterations and status, the controller's status and, with
        offset-free tracking on, the disturbance estimate d (3,) in N (m/s^2)."""
        t = self.tele
        if not t.enabled:
            return
        status = str(status)
        if status != self._status:  # a lane and a log entry on change (OSQP's own string flips often)
            if self._status is not None or status != "ok":
                level = "INFO" if status == "ok" else "WARN"
                text_event(t, T.UAV_LOG, stamp_s, f"MPC: status {status}, OSQP {osqp_status}", level)
            t.enqueue("uav.mpc_status", stamp_s, _log_state, T.UAV_MPC_STATUS, status)
            self._status = status
        scalars = [(T.UAV_SERIES_MPC_TIME, float(solve_ms)), (f"{T.UAV_SERIES_MPC_QP}/iterations", float(iterations))]
        if disturbance_N_m_s2 is not None:
            scalars += [(f"{T.UAV_SERIES_MPC_DISTURBANCE}/{axis}", float(v)) for axis, v in zip("xyz", disturbance_N_m_s2)]
        t.submit("uav.mpc", "series", stamp_s, log_scalars, scalars)

    def link_ages(self, stamp_s: float, ages_s: Mapping[str, float]) -> None:
        t = self.tele
        if not t.enabled or not t.due("uav.links", "health", stamp_s):
            return
        t.enqueue("uav.links", stamp_s, log_scalars,
                  [(f"{T.UAV_SERIES_LINK}/{name}", float(age)) for name, age in ages_s.items()])

    def mode(self, stamp_s: float, mode: str, reason: str = "") -> None:
        """Log the node's state when it changes (call it every cycle or on transitions)."""
        t = self.tele
        if not t.enabled or mode == self._mode:
            return
        prev, self._mode = self._mode, mode
        text = f"mode {prev} -> {mode}" if prev is not None else f"mode {mode}"
        if reason:
            text += f": {reason}"
        t.enqueue("uav.mode", stamp_s, _log_mode, str(mode), text, MODE_LEVELS.get(mode, "INFO"))

    def text(self, stamp_s: float, text: str, level: str = "INFO") -> None:
        if self.tele.enabled:
            text_event(self.tele, T.UAV_LOG, stamp_s, text, level)


def bench_telemetry(cycles: int = 2000, rate_hz: float = 50.0, rrd_path: str | None = None) -> dict:
    """Caller-side cost of one control cycle's logging (one core): a 640x480 image, the estimate,
    the plan (21 x 13), the forecast (20), MPC stats, link ages, estimator std per cycle, fed
    ``cycles`` cycles at ``rate_hz`` on a simulated clock as fast as possible. Returns µs per
    cycle and per call (p50, p99) for disabled and file-sink telemetry, the drops, and the time
    the logging thread needed to drain (s). ``rrd_path`` None: a temporary file."""
    import tempfile

    from common.telemetry import TelemetryConfig

    cam, gim = CameraConfig(), GimbalConfig()
    rng = np.random.default_rng(0)
    image = (rng.random((cam.height_px, cam.width_px)) * 60).astype(np.uint8)
    corners = {i: np.array([[100, 100], [140, 100], [140, 140], [100, 140]], float) + 50 * i for i in range(4)}
    x = np.zeros(NX)
    x[2], x[6] = 3.0, 1.0
    plan = np.tile(x, (21, 1))
    fa, fw = np.zeros(20), np.full(20, 0.1)
    out: dict = {"cycles": cycles, "rate_hz": rate_hz, "calls_per_cycle": 8}
    with tempfile.TemporaryDirectory() as tmp:
        for label, cfg in (("disabled", TelemetryConfig()),
                           ("rrd", TelemetryConfig(rrd=rrd_path or f"{tmp}/bench.rrd", send_blueprint=False))):
            tele = Telemetry(cfg, node="bench")
            uav = UAVTelemetry(tele, cam, gim)
            per_cycle = []
            for k in range(cycles):
                s = k / rate_hz
                t0 = time.perf_counter()
                uav.camera(s, image, corners, (10.0, -5.0))
                uav.estimate(s, x)
                uav.plan(s, plan)
                uav.reference(s, plan)
                uav.target_motion(s, 1.0, 0.1, 0.1, fa, fw, 0.1)
                uav.mpc(s, 0.6, 12, "solved", "ok")
                uav.link_ages(s, {"camera": 0.01, "ugv_motion": 0.02})
                uav.estimator_std(s, np.full(3, 0.05), np.full(3, 0.01))
                per_cycle.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tele.close()
            drain = time.perf_counter() - t0
            us = np.array(per_cycle) * 1e6
            st = tele.stats()
            out[label] = {"cycle_us_p50": float(np.percentile(us, 50)), "cycle_us_p99": float(np.percentile(us, 99)),
                          "call_us_p50": float(np.percentile(us, 50) / 8), "dropped_full": st.dropped_full,
                          "logged": st.logged, "skipped_rate": st.skipped_rate, "close_s": drain}
    return out


def bench_loop_jitter(duration_s: float = 5.0, rate_hz: float = 50.0, work_ms: float = 0.6,
                      rrd_path: str | None = None) -> dict:
    """What the logging thread does to a control loop (one core: run under ``taskset -c 0``):
    a ``rate_hz`` loop that busy-works ``work_ms`` per cycle and logs one cycle's telemetry (as
    in ``bench_telemetry``), real time for ``duration_s``, without and with an .rrd sink.
    Returns the wake-up lateness (ms, p50 / p99 / max) and the cycle's logging cost (µs)."""
    import tempfile

    from common.telemetry import TelemetryConfig

    cam, gim = CameraConfig(), GimbalConfig()
    rng = np.random.default_rng(0)
    image = (rng.random((cam.height_px, cam.width_px)) * 60).astype(np.uint8)
    corners = {i: np.array([[100, 100], [140, 100], [140, 140], [100, 140]], float) + 50 * i for i in range(4)}
    x = np.zeros(NX)
    x[2], x[6] = 3.0, 1.0
    plan = np.tile(x, (21, 1))
    fa, fw = np.zeros(20), np.full(20, 0.1)
    out: dict = {"duration_s": duration_s, "rate_hz": rate_hz, "work_ms": work_ms}
    with tempfile.TemporaryDirectory() as tmp:
        for label, cfg in (("disabled", TelemetryConfig()),
                           ("rrd", TelemetryConfig(rrd=rrd_path or f"{tmp}/jitter.rrd"))):
            tele = Telemetry(cfg, node="bench")
            tele.connected.wait(10.0)
            uav = UAVTelemetry(tele, cam, gim)
            period = 1.0 / rate_hz
            late, cost = [], []
            t_start = time.perf_counter()
            k = 0
            while True:
                deadline = t_start + k * period
                now = time.perf_counter()
                if now < deadline:
                    time.sleep(deadline - now)
                woke = time.perf_counter()
                if woke - t_start > duration_s:
                    break
                late.append(woke - deadline)
                busy_until = woke + work_ms * 1e-3
                while time.perf_counter() < busy_until:
                    pass
                s = time.time()
                c0 = time.perf_counter()
                uav.camera(s, image, corners, (10.0, -5.0))
                uav.estimate(s, x)
                uav.plan(s, plan)
                uav.reference(s, plan)
                uav.target_motion(s, 1.0, 0.1, 0.1, fa, fw, 0.1)
                uav.mpc(s, 0.6, 12, "solved", "ok")
                uav.link_ages(s, {"camera": 0.01, "ugv_motion": 0.02})
                uav.estimator_std(s, np.full(3, 0.05), np.full(3, 0.01))
                cost.append(time.perf_counter() - c0)
                k += 1
                behind = time.perf_counter() - (t_start + k * period)
                if behind > 0.0:  # missed deadlines are skipped, not bunched (as common.rate.RateLoop)
                    k += int(behind / period) + 1
            tele.close()
            lt = np.array(late) * 1e3
            cu = np.array(cost) * 1e6
            st = tele.stats()
            out[label] = {"late_ms_p50": float(np.percentile(lt, 50)), "late_ms_p99": float(np.percentile(lt, 99)),
                          "late_ms_max": float(lt.max()), "log_us_p50": float(np.percentile(cu, 50)),
                          "log_us_p99": float(np.percentile(cu, 99)), "cycles": len(lt),
                          "dropped_full": st.dropped_full, "logged": st.logged}
    return out
