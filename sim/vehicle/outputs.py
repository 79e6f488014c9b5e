"""What ``copa sim vehicle`` publishes besides MAVLink: the camera and the truth.

- ``CameraPublisher``: a frame sink (``SimVehicleNode.frame_sinks``) rendering the simulated
  camera (``sim.render``, the bundle texture from the bundle config, the calibration's
  distortion, noise, blur, exposure) at the capture time and publishing it as a bulk
  ``CameraFrameHeader`` on ``copa/<fleet>/uav/<uav>/camera`` after the configured latency (the
  frame's stamp stays its capture time).
- ``TruthPublisher``: ``SimUAVTruth`` on ``copa/<fleet>/sim/uav/<uav>/truth`` at its rate (the UAV
  absolute and relative to the UGV, the projection of N's origin, the autopilot's state and the
  longest gap between OFFBOARD setpoints), for scoring a loopback run; and the simulator's Rerun
  truth (``sim.telemetry``) when telemetry is on.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from common.camera import Camera
from common.config import VehicleConfig
from common.messages import SimUAVTruth
from common.model import IX_P, IX_Q, IX_UI, IX_VI, ModelParams
from common.topics import topic
from sim.config import SimConfig
from sim.render import world_from_truth
from sim.render.camera import make_renderer
from sim.sensors import relative_truth
from uav_agent.perception.frames import frame_to_message
from uav_agent.perception.types import CameraFrame

MAX_REPORTED_PX = 1.0e5  # |u_I|, |v_I| beyond this (the target almost beside the camera) are sent as None


class CameraPublisher:
    """Render and publish camera frames (see the module docstring). ``perception``: the agent's
    perception setup (``uav_agent.perception.setup``: the calibration and bundle its detector
    uses); frames are published ``render.latency_s`` after their capture. ``image_filter``
    (fault injection, ``sim.vehicle.faults``; None by default): image -> the image to publish,
    or None to publish nothing (the frame's sequence number is used up all the same)."""

    def __init__(self, transport, uav_id: str, vehicle: VehicleConfig, sim_cfg: SimConfig, perception,
                 rng: np.random.Generator, clock):
        self.renderer = make_renderer(perception, sim_cfg, rng)
        self.pub = transport.publisher(topic("uav_camera"), uav_id)
        self.p_C_in_B = np.asarray(vehicle.gimbal.p_C_in_B_m, dtype=float)
        self.delay_s = sim_cfg.render.latency_s
        self.clock = clock
        self._pending: collections.deque = collections.deque()
        self.seq = 0
        self.published = 0
        self.image_filter = None

    def __call__(self, world) -> None:
        """Frame sink: render the world now (its capture time), publish what is due."""
        if world.ugv is not None:
            u = world.ugv
            rw = world_from_truth(world.stamp_s, world.p_B_in_W, world.v_B_in_W, world.q_W_B, world.omega_B,
                                  world.gimbal_angle, world.gimbal_rate, self.p_C_in_B, u.p_N_in_W, u.yaw_rad,
                                  u.v_N_in_W, u.omega_z)
            image = self.renderer.render(rw)
            if self.image_filter is not None:
                image = self.image_filter(image)
            if image is None:
                self.seq += 1
                self.flush()
                return
            self._pending.append(CameraFrame(stamp_s=world.stamp_s, image=image, seq=self.seq, source="sim_camera"))
            self.seq += 1
        self.flush()

    def flush(self) -> None:
        now = self.clock()
        while self._pending and self._pending[0].stamp_s + self.delay_s <= now + 1e-3:
            header, data = frame_to_message(self._pending.popleft())
            self.pub.put_bulk(header, data)
            self.published += 1


class TruthPublisher:
    """``SimUAVTruth`` at ``rate_hz`` of simulated time (and the Rerun truth)."""

    def __init__(self, transport, uav_id: str, vehicle: VehicleConfig, rate_hz: float, sim_telemetry=None):
        self.pub = transport.publisher(topic("sim_uav_truth"), uav_id) if transport is not None else None
        self.params = ModelParams.from_config(vehicle.camera, vehicle.gimbal)
        self.camera = Camera.from_config(vehicle.camera)
        self.period_s = 1.0 / rate_hz
        self._next_s = 0.0
        self.tele = sim_telemetry

    def due(self, t_sim_s: float) -> bool:
        """A truth message is due at simulated time t_sim_s (s)."""
        return t_sim_s + 1e-9 >= self._next_s

    def publish(self, world, gap_max_s: float) -> None:
        self._next_s = max(self._next_s + self.period_s, world.t_sim_s)
        tr = relative_truth(world.p_B_in_W, world.v_B_in_W, world.q_W_B, world.ugv, world.gimbal_angle,
                            self.params, self.camera)
        x = tr.x
        u, v = float(x[IX_UI]), float(x[IX_VI])
        # N's origin almost in the camera's plane projects arbitrarily far: report none then
        finite = math.isfinite(u) and math.isfinite(v) and max(abs(u), abs(v)) < MAX_REPORTED_PX
        if self.pub is not None:
            self.pub.put(SimUAVTruth(
                stamp_s=world.stamp_s, t_sim_s=world.t_sim_s, p_B_in_W=tuple(map(float, world.p_B_in_W)),
                v_B_in_W=tuple(map(float, world.v_B_in_W)), q_W_B=tuple(map(float, world.q_W_B)),
                gimbal_angle=float(world.gimbal_angle), p_B_in_N=tuple(map(float, x[IX_P])),
                q_N_B=tuple(map(float, x[IX_Q])), u_I=u if finite else None, v_I=v if finite else None,
                visible=bool(tr.visible), horizontal_distance_m=float(tr.horizontal_distance_m), armed=world.armed,
                mode=world.mode, offboard_setpoint_gap_max_s=float(gap_max_s)))
        if self.tele is not None:
            ugv = world.ugv
            self.tele.truth(world.stamp_s, world.p_B_in_W, world.q_W_B, ugv.p_N_in_W, ugv.yaw_rad, x, tr.visible)
            self.tele.ugv_motion(world.stamp_s, ugv.v_x, ugv.a_x, ugv.omega_z)
