"""The simulator's telemetry (``common.telemetry``): the truth, for comparison with the agents'.

``SimTelemetry(tele)``; stamps in s on the simulator's clock (simulated time in-process, the
wall clock in the real-time vehicle / UGV nodes). Entities:

    sim/truth/world/{uav,ugv}          poses in W (Transform3D + box + axes)       scene_hz
    sim/truth/world/{uav,ugv}_path     the last ``trail_s`` of both positions      path_hz
    sim/truth/in_N/uav                 the true relative pose in N (drawn in the N view
                                       next to the estimate)                         scene_hz
    sim/truth/series/image/{u_I_px, v_I_px}                 truth projection      series_hz
    sim/truth/series/attitude/{gimbal_angle_deg, body_pitch_deg}                  series_hz
    sim/truth/series/ugv/{v_x_m_s, a_x_m_s2, omega_z_rad_s}                        series_hz
    sim/log

``truth(stamp_s, p_B_in_W, q_W_B, p_N_in_W, yaw_N_rad, x_rel, visible)``: p (3,) m in W,
q_W_B (4,) wxyz, the UGV's yaw (rad, about z_W), x_rel (13,) the true relative state
(``sim.sensors.relative_truth(...).x``; u_I, v_I NaN or ``visible`` False when the target is
not in view: no image sample is drawn). ``ugv_motion(stamp_s, v_x, a_x, omega_z)``: the UGV's
true motion (m/s, m/s^2, rad/s). ``text(stamp_s, text, level)``.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from common import telemetry as T
from common.rotations import quat_from_yaw, quat_wxyz_to_xyzw
from common.telemetry import Telemetry, log_scalars, log_series_styles, text_event
from uav_agent.telemetry import BODY_HALF_SIZE_M, UGV_HALF_SIZE_M, body_pitch_rad

NX = 13
AXIS_LENGTH_M = 0.6
TRAIL_RADIUS_M = 0.02


def _log_statics(rec) -> None:
    import rerun as rr

    rec.log(T.SIM_WORLD_UAV, rr.Boxes3D(half_sizes=[BODY_HALF_SIZE_M], colors=[T.COLOR_UAV], labels=["UAV"]),
            rr.TransformAxes3D(AXIS_LENGTH_M), static=True)
    rec.log(T.SIM_WORLD_UGV, rr.Boxes3D(half_sizes=[UGV_HALF_SIZE_M], centers=[[0.0, 0.0, -UGV_HALF_SIZE_M[2]]],
                                        colors=[T.COLOR_UGV], labels=["UGV"]),
            rr.TransformAxes3D(AXIS_LENGTH_M), static=True)
    rec.log(T.SIM_IN_N_UAV, rr.Boxes3D(half_sizes=[BODY_HALF_SIZE_M], colors=[T.COLOR_TRUTH], labels=["truth"]),
            rr.TransformAxes3D(0.25), static=True)
    log_series_styles(rec, [
        (f"{T.SIM_SERIES_IMAGE}/u_I_px", "u_I truth", T.COLOR_TRUTH),
        (f"{T.SIM_SERIES_IMAGE}/v_I_px", "v_I truth", (190, 190, 190)),
        (f"{T.SIM_SERIES_ATTITUDE}/gimbal_angle_deg", "gimbal θ truth", T.COLOR_TRUTH),
        (f"{T.SIM_SERIES_ATTITUDE}/body_pitch_deg", "body pitch truth", (190, 190, 190)),
        (f"{T.SIM_SERIES_UGV}/v_x_m_s", "v_x truth", T.COLOR_TRUTH),
        (f"{T.SIM_SERIES_UGV}/a_x_m_s2", "truth", T.COLOR_TRUTH),
        (f"{T.SIM_SERIES_UGV}/omega_z_rad_s", "truth", T.COLOR_TRUTH),
    ])


def _log_poses(rec, p_B_in_W, q_W_B, p_N_in_W, yaw_N_rad, x_rel) -> None:
    import rerun as rr

    rec.log(T.SIM_WORLD_UAV, rr.Transform3D(translation=p_B_in_W, quaternion=quat_wxyz_to_xyzw(q_W_B)))
    rec.log(T.SIM_WORLD_UGV, rr.Transform3D(translation=p_N_in_W, quaternion=quat_wxyz_to_xyzw(quat_from_yaw(yaw_N_rad))))
    rec.log(T.SIM_IN_N_UAV, rr.Transform3D(translation=x_rel[0:3], quaternion=quat_wxyz_to_xyzw(x_rel[6:10])))


def _log_trails(rec, uav: np.ndarray, ugv: np.ndarray) -> None:
    import rerun as rr

    rec.log(T.SIM_WORLD_UAV_PATH, rr.LineStrips3D([uav], colors=[T.COLOR_UAV], radii=TRAIL_RADIUS_M))
    rec.log(T.SIM_WORLD_UGV_PATH, rr.LineStrips3D([ugv], colors=[T.COLOR_UGV], radii=TRAIL_RADIUS_M))


def _log_truth_series(rec, x_rel: np.ndarray, visible: bool) -> None:
    pairs = [(f"{T.SIM_SERIES_ATTITUDE}/gimbal_angle_deg", math.degrees(x_rel[12])),
             (f"{T.SIM_SERIES_ATTITUDE}/body_pitch_deg", math.degrees(body_pitch_rad(x_rel[6:10])))]
    if visible:
        pairs += [(f"{T.SIM_SERIES_IMAGE}/u_I_px", x_rel[10]), (f"{T.SIM_SERIES_IMAGE}/v_I_px", x_rel[11])]
    log_scalars(rec, pairs)


class SimTelemetry:
    """The simulator's truth logger (see the module docstring)."""

    def __init__(self, tele: Telemetry, trail_s: float = 20.0):
        self.tele = tele
        n = max(2, int(trail_s * tele.cfg.rates.scene_hz))
        self._uav_trail: collections.deque = collections.deque(maxlen=n)
        self._ugv_trail: collections.deque = collections.deque(maxlen=n)
        if tele.enabled:
            tele.static("sim.statics", _log_statics)

    def truth(self, stamp_s: float, p_B_in_W: np.ndarray, q_W_B: np.ndarray, p_N_in_W: np.ndarray,
              yaw_N_rad: float, x_rel: np.ndarray, visible: bool = True) -> None:
        t = self.tele
        if not t.enabled:
            return
        x = np.array(x_rel, dtype=float).reshape(-1)
        pb = np.array(p_B_in_W, dtype=float).reshape(-1)
        qb = np.array(q_W_B, dtype=float).reshape(-1)
        pn = np.array(p_N_in_W, dtype=float).reshape(-1)
        if x.shape != (NX,) or pb.shape != (3,) or qb.shape != (4,) or pn.shape != (3,) or not (
                np.all(np.isfinite(pb)) and np.all(np.isfinite(qb)) and np.all(np.isfinite(pn))
                and np.all(np.isfinite(x[:10])) and math.isfinite(yaw_N_rad)):
            t.reject(f"truth: shapes p_B_in_W {pb.shape} q_W_B {qb.shape} p_N_in_W {pn.shape} x_rel {x.shape} "
                     f"(3, 4, 3, 13) and finite values expected")
            return
        if t.due("sim.poses", "scene", stamp_s):
            t.enqueue("sim.poses", stamp_s, _log_poses, pb, qb, pn, float(yaw_N_rad), x)
            self._uav_trail.append(pb)
            self._ugv_trail.append(pn)
            if len(self._uav_trail) >= 2 and t.due("sim.trails", "path", stamp_s):
                t.enqueue("sim.trails", stamp_s, _log_trails, np.array(self._uav_trail), np.array(self._ugv_trail))
        vis = bool(visible) and math.isfinite(x[10]) and math.isfinite(x[11])
        t.submit("sim.series", "series", stamp_s, _log_truth_series, x, vis)

    def ugv_motion(self, stamp_s: float, v_x: float, a_x: float, omega_z: float) -> None:
        t = self.tele
        if t.enabled:
            t.submit("sim.ugv_motion", "series", stamp_s, log_scalars, [
                (f"{T.SIM_SERIES_UGV}/v_x_m_s", float(v_x)), (f"{T.SIM_SERIES_UGV}/a_x_m_s2", float(a_x)),
                (f"{T.SIM_SERIES_UGV}/omega_z_rad_s", float(omega_z))])

    def text(self, stamp_s: float, text: str, level: str = "INFO") -> None:
        if self.tele.enabled:
            text_event(self.tele, T.SIM_LOG, stamp_s, text, level)
