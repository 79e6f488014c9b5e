"""The simulated camera: renders what the UAV's camera sees (``README.md`` in this folder).

``CameraRenderer`` renders a ``RenderWorld`` (camera and UGV poses and velocities at a capture);
``world_from_truth`` builds one from the simulator's states; ``CameraSchedule`` / ``FrameDelay``
say when frames are captured and delivered on the controller clock; ``bench_render`` times it.
"""

from sim.render.renderer import CameraRenderer, RenderInfo
from sim.render.schedule import CameraSchedule, FrameDelay
from sim.render.textures import PlanarTexture, synthetic_bundle
from sim.render.world import RenderWorld, camera_pose_in_W, camera_velocity, world_from_truth

__all__ = [
    "CameraRenderer",
    "CameraSchedule",
    "FrameDelay",
    "PlanarTexture",
    "RenderInfo",
    "RenderWorld",
    "camera_pose_in_W",
    "camera_velocity",
    "synthetic_bundle",
    "world_from_truth",
]
