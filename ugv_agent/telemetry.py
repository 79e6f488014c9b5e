"""The UGV agent's telemetry (``common.telemetry``): encoder counts, wheel speeds, the estimate.

``UGVTelemetry(tele, robot_id, ugv)``; stamps in s on the agent's clock (``time.time()``, the
encoder readings' and the motion messages' clock). Entities under ``ugv/<robot_id>/``:

    encoders/{left,right}_ticks          cumulative counts                       health_hz
    wheels/{left,right}_m_s              wheel ground speeds between readings     series_hz
    estimate/{v_x_m_s, a_x_m_s2, omega_z_rad_s, valid}   what the agent publishes  series_hz
    log                                  text: estimator resets, counters

``reading(stamp_s, left_ticks, right_ticks)`` for each encoder reading (wheel speeds are the
tick differences to the previous reading over its time step, the odometry's own definition);
``estimate(stamp_s, v_x, a_x, omega_z, valid)`` for each published estimate (invalid values
are not plotted, ``valid`` is); ``text(stamp_s, text, level)``.
"""

from __future__ import annotations

import math

from common import telemetry as T
from common.config import UGVConfig
from common.telemetry import Telemetry, log_scalars, log_series_styles, text_event


def _log_statics(rec, robot_id: str) -> None:
    p = lambda *parts: T.ugv_path(robot_id, *parts)  # noqa: E731
    log_series_styles(rec, [
        (p("wheels", "left_m_s"), f"left wheel ({robot_id})", (31, 119, 180)),
        (p("wheels", "right_m_s"), f"right wheel ({robot_id})", (44, 160, 44)),
        (p("estimate", "v_x_m_s"), f"v_x ({robot_id})", (214, 39, 40)),
        (p("estimate", "a_x_m_s2"), f"a_x ({robot_id})", (255, 127, 14)),
        (p("estimate", "omega_z_rad_s"), f"ω_z ({robot_id})", (148, 103, 189)),
        (p("estimate", "valid"), f"valid ({robot_id})", (127, 127, 127)),
    ])


class UGVTelemetry:
    """The UGV agent's logger (see the module docstring)."""

    def __init__(self, tele: Telemetry, robot_id: str, ugv: UGVConfig):
        self.tele = tele
        self.robot_id = robot_id
        self._m_per_tick = 2.0 * math.pi * ugv.wheel_radius_m / ugv.encoder_ticks_per_rev
        self._prev: tuple[float, int, int] | None = None
        self._paths = {k: T.ugv_path(robot_id, *k.split("/")) for k in (
            "encoders/left_ticks", "encoders/right_ticks", "wheels/left_m_s", "wheels/right_m_s",
            "estimate/v_x_m_s", "estimate/a_x_m_s2", "estimate/omega_z_rad_s", "estimate/valid")}
        self.log_path = T.ugv_path(robot_id, "log")
        if tele.enabled:
            tele.static(f"ugv.{robot_id}.statics", _log_statics, robot_id)

    def reading(self, stamp_s: float, left_ticks: int, right_ticks: int) -> None:
        t = self.tele
        if not t.enabled:
            return
        prev, self._prev = self._prev, (float(stamp_s), int(left_ticks), int(right_ticks))
        p = self._paths
        t.submit(f"ugv.{self.robot_id}.ticks", "health", stamp_s, log_scalars, [
            (p["encoders/left_ticks"], float(left_ticks)), (p["encoders/right_ticks"], float(right_ticks))])
        if prev is None or not stamp_s > prev[0]:
            return
        dt = stamp_s - prev[0]
        t.submit(f"ugv.{self.robot_id}.wheels", "series", stamp_s, log_scalars, [
            (p["wheels/left_m_s"], (left_ticks - prev[1]) * self._m_per_tick / dt),
            (p["wheels/right_m_s"], (right_ticks - prev[2]) * self._m_per_tick / dt)])

    def estimate(self, stamp_s: float, v_x: float, a_x: float, omega_z: float, valid: bool,
                 v_x_valid: bool | None = None, a_x_valid: bool | None = None,
                 omega_z_valid: bool | None = None) -> None:
        """The published estimate; each value is plotted when its own flag (default: ``valid``) holds."""
        t = self.tele
        if not t.enabled:
            return
        p = self._paths
        nan = math.nan
        vv = valid if v_x_valid is None else v_x_valid
        av = valid if a_x_valid is None else a_x_valid
        wv = valid if omega_z_valid is None else omega_z_valid
        t.submit(f"ugv.{self.robot_id}.estimate", "series", stamp_s, log_scalars, [
            (p["estimate/v_x_m_s"], float(v_x) if vv else nan),
            (p["estimate/a_x_m_s2"], float(a_x) if av else nan),
            (p["estimate/omega_z_rad_s"], float(omega_z) if wv else nan),
            (p["estimate/valid"], 1.0 if valid else 0.0)])

    def text(self, stamp_s: float, text: str, level: str = "INFO") -> None:
        if self.tele.enabled:
            text_event(self.tele, self.log_path, stamp_s, text, level)
