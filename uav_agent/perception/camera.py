"""Camera sources behind one interface (the driver pattern of ``ugv_agent/encoders.py``).

``CameraSource.read() -> CameraFrame | None``: the next good frame, or None when there is none now
(end of a file or folder, an empty queue, a device that failed). Every frame carries its capture
time ``stamp_s`` (s, on the caller's clock) and a ``seq`` rising by one per frame the source
produced (gaps = frames skipped as corrupt or dropped). A corrupt frame -- empty, not uint8, not
(H, W) / (H, W, 3), or a size other than the calibration's (``expected_size``) -- is skipped and
counted by reason (``counters()``), never raised.

Three sources (``make_camera(cfg)``, ``cfg`` one of ``CameraSourceConfig``, told apart by ``kind``):

- ``video``: ``cv2.VideoCapture`` on a device index ("0"), a file, a GStreamer pipeline or an
  RTSP/HTTP URL. The stamp is taken with the caller's clock when ``grab()`` returns, minus
  ``stamp_offset_s`` (the camera's exposure-to-delivery latency, if known); ``retrieve()`` decodes
  afterwards, so decoding time does not enter the stamp. A live source that fails is reopened
  after ``reopen_interval_s``; a file ends (``finished``).
- ``folder``: the images of a folder, sorted by name (``patterns``), read once or looped. Stamps:
  ``stamps: rate`` gives ``start_s + i / rate_hz`` for the i-th file (a recorded sequence replayed
  at its rate), ``stamps: mtime`` the file's modification time (``os.stat``, s since the epoch).
  Unreadable files count as corrupt.
- ``queue``: frames pushed in process (``push(frame)`` / ``push_image(image, stamp_s)``) by a
  simulator, thread-safe; at most ``queue_size`` wait, the oldest are dropped first (counted).
  Over Zenoh, frames travel as bulk ``CameraFrameHeader`` messages: ``frames.py`` converts.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import threading
import time
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, field_validator

from common.config import StrictModel
from uav_agent.perception.detector import frame_problem
from uav_agent.perception.types import CameraFrame

log = logging.getLogger(__name__)

LOG_INTERVAL_S = 5.0
IMAGE_PATTERNS = ("*.png", "*.jpg", "*.jpeg", "*.bmp", "*.pgm", "*.ppm", "*.tif", "*.tiff")


def _reason_key(problem: str) -> str:
    """'corrupt_<first word>' for counters: corrupt_empty, corrupt_dtype, corrupt_shape, corrupt_size."""
    word = problem.split()[0] if problem else "unknown"
    return "corrupt_" + {"not": "type"}.get(word, word)


class CameraSource(ABC):
    """A source of camera frames (see the module docstring)."""

    name: str = "camera"

    def __init__(self, expected_size: tuple[int, int] | None = None, mono8: bool = False):
        """expected_size: (width, height) px of good frames (the calibration's), None: any size;
        mono8: convert colour frames to mono8."""
        self.expected_size = expected_size
        self.mono8 = mono8
        self._counts: collections.Counter[str] = collections.Counter(frames=0, corrupt=0)
        self._lock = threading.Lock()
        self._seq = 0
        self._last_log = -math.inf

    @abstractmethod
    def read(self) -> CameraFrame | None:
        """The next good frame, or None when none is available now (never raises on bad data)."""

    def counters(self) -> dict[str, int]:
        """Cumulative counts: 'frames' (returned), 'corrupt' (skipped) and per-source extras."""
        with self._lock:
            return dict(self._counts)

    def close(self) -> None:  # noqa: B027 - optional
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # helpers for the sources
    def _count(self, key: str, text: str = "") -> None:
        with self._lock:
            self._counts[key] += 1
            total = self._counts[key]
            now = time.monotonic()
            due = bool(text) and now - self._last_log >= LOG_INTERVAL_S
            if due:
                self._last_log = now
        if due:
            log.warning("camera %s: %s (%s: %d in total)", self.name, text, key, total)

    def _checked(self, image, stamp_s: float):
        """The image (converted to mono8 if asked) if it is a good frame, else None (counted as
        corrupt, and the frame's seq is used up: gaps show skipped frames)."""
        w, h = self.expected_size if self.expected_size else (None, None)
        problem = frame_problem(image, w, h)
        if problem or not math.isfinite(stamp_s):
            problem = problem or f"non-finite stamp {stamp_s}"
            self._count("corrupt", f"corrupt frame skipped: {problem}")
            self._count(_reason_key(problem))
            with self._lock:
                self._seq += 1
            return None
        if self.mono8 and image.ndim == 3:
            import cv2

            image = image[:, :, 0] if image.shape[2] == 1 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        return image

    def _accept(self, image, stamp_s: float) -> CameraFrame | None:
        """A checked frame numbered by the source, or None (counted as corrupt)."""
        image = self._checked(image, stamp_s)
        if image is None:
            return None
        with self._lock:
            seq = self._seq
            self._seq += 1
            self._counts["frames"] += 1
        return CameraFrame(stamp_s=float(stamp_s), image=image, seq=seq, source=self.name)


# --------------------------------------------------------------------------------------------
# cv2.VideoCapture
# --------------------------------------------------------------------------------------------

_APIS = {"any": "CAP_ANY", "ffmpeg": "CAP_FFMPEG", "gstreamer": "CAP_GSTREAMER", "v4l2": "CAP_V4L2"}


class VideoCaptureConfig(StrictModel):
    """``cv2.VideoCapture``: a device index ("0"), a video file, a GStreamer pipeline or a URL."""

    kind: Literal["video"] = "video"
    source: str = Field("0", min_length=1, description="device index, file path, GStreamer pipeline or URL")
    api: Literal["any", "ffmpeg", "gstreamer", "v4l2"] = Field("any", description="OpenCV capture backend")
    width_px: int | None = Field(None, gt=0, le=100000, description="frame width to request from a device")
    height_px: int | None = Field(None, gt=0, le=100000, description="frame height to request from a device")
    fps: float | None = Field(None, gt=0.0, le=10000.0, allow_inf_nan=False, description="rate to request (Hz)")
    stamp_offset_s: float = Field(0.0, ge=0.0, le=10.0, allow_inf_nan=False,
                                  description="subtracted from the grab time: exposure-to-delivery latency (s)")
    reopen_interval_s: float = Field(1.0, gt=0.0, le=3600.0, allow_inf_nan=False,
                                     description="wait before reopening a failed live source (s)")
    mono8: bool = Field(False, description="convert frames to mono8 at the source")


class VideoCaptureCamera(CameraSource):
    name = "video"

    def __init__(self, cfg: VideoCaptureConfig, expected_size: tuple[int, int] | None = None, clock=time.time):
        """clock: () -> s, the caller's clock, read when grab() returns."""
        super().__init__(expected_size, cfg.mono8)
        self.cfg = cfg
        self._clock = clock
        self.is_file = not cfg.source.isdigit() and Path(cfg.source).is_file()
        self.finished = False
        self._cap = None
        self._next_open = -math.inf
        self._open()

    def _open(self) -> None:
        import cv2

        src: int | str = int(self.cfg.source) if self.cfg.source.isdigit() else self.cfg.source
        try:
            cap = cv2.VideoCapture(src, getattr(cv2, _APIS[self.cfg.api]))
            opened = cap.isOpened()
        except Exception as err:  # noqa: BLE001 - cv2 raises cv2.error / SystemError on odd input
            cap, opened = None, False
            self._count("open_errors", f"cannot open {self.cfg.source!r}: {err}")
        if not opened:
            if cap is not None:
                self._count("open_errors", f"cannot open {self.cfg.source!r}")
                cap.release()
            self._cap = None
            self._next_open = time.monotonic() + self.cfg.reopen_interval_s
            if self.is_file:
                self.finished = True
            return
        for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, self.cfg.width_px),
                            (cv2.CAP_PROP_FRAME_HEIGHT, self.cfg.height_px), (cv2.CAP_PROP_FPS, self.cfg.fps)):
            if value is not None:
                cap.set(prop, float(value))
        self._cap = cap

    @property
    def is_open(self) -> bool:
        return self._cap is not None

    MAX_SKIPPED = 8
    """Corrupt frames one read() skips before it returns None (a live source delivers the next)."""

    def read(self) -> CameraFrame | None:
        for _ in range(self.MAX_SKIPPED):
            frame, again = self._read_once()
            if frame is not None or not again:
                return frame
        return None

    def _read_once(self) -> tuple[CameraFrame | None, bool]:
        """(frame, try again): try again after a corrupt frame."""
        if self.finished:
            return None, False
        if self._cap is None:
            if time.monotonic() < self._next_open:
                return None, False
            self._open()
            if self._cap is None:
                return None, False
        try:
            grabbed = self._cap.grab()
            stamp = self._clock() - self.cfg.stamp_offset_s
            ok, image = self._cap.retrieve() if grabbed else (False, None)
        except Exception as err:  # noqa: BLE001
            grabbed, ok, image = False, False, None
            self._count("read_errors", f"{self.cfg.source!r} failed: {err}")
        if not grabbed:
            if self.is_file:
                self.finished = True  # end of the file
            else:
                self._count("read_errors", f"{self.cfg.source!r} delivered no frame; reopening")
                self._cap.release()
                self._cap = None
                self._next_open = time.monotonic() + self.cfg.reopen_interval_s
            return None, False
        if not ok:
            self._count("corrupt", "a grabbed frame did not decode")
            self._count("corrupt_decode")
            return None, True
        frame = self._accept(image, stamp)
        return frame, frame is None

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


# --------------------------------------------------------------------------------------------
# A folder of images
# --------------------------------------------------------------------------------------------


class FolderCameraConfig(StrictModel):
    """The images of a folder, sorted by file name."""

    kind: Literal["folder"] = "folder"
    path: str = Field(min_length=1, description="folder of images")
    patterns: list[str] = Field(default_factory=lambda: list(IMAGE_PATTERNS), min_length=1,
                                description="file name patterns (glob)")
    stamps: Literal["rate", "mtime"] = Field(
        "rate", description="'rate': start_s + i / rate_hz for the i-th file; 'mtime': the file's modification time")
    rate_hz: float = Field(30.0, gt=0.0, le=10000.0, allow_inf_nan=False, description="replay rate (Hz) for 'rate'")
    start_s: float = Field(0.0, ge=0.0, allow_inf_nan=False, description="stamp of the first file for 'rate' (s)")
    loop: bool = Field(False, description="start again after the last file (stamps keep rising)")
    mono8: bool = Field(False, description="read as mono8")

    @field_validator("path")
    @classmethod
    def _is_folder(cls, v: str) -> str:
        if not Path(v).is_dir():
            raise ValueError(f"not a folder: {v}")
        return v


class FolderCamera(CameraSource):
    name = "folder"

    def __init__(self, cfg: FolderCameraConfig, expected_size: tuple[int, int] | None = None):
        super().__init__(expected_size, cfg.mono8)
        self.cfg = cfg
        root = Path(cfg.path)
        files = {p for pattern in cfg.patterns for p in root.glob(pattern) if p.is_file()}
        self.files: list[Path] = sorted(files, key=lambda p: p.name)
        self._i = 0  # files taken so far, over all loops
        self.finished = not self.files

    def read(self) -> CameraFrame | None:
        import cv2

        flags = cv2.IMREAD_GRAYSCALE if self.cfg.mono8 else cv2.IMREAD_UNCHANGED
        for _ in range(len(self.files)):  # at most one pass over the folder per call
            if self.finished:
                return None
            n = len(self.files)
            if self._i >= n and not self.cfg.loop:
                self.finished = True
                return None
            i = self._i
            self._i += 1
            path = self.files[i % n]
            if self.cfg.stamps == "rate":
                stamp = self.cfg.start_s + i / self.cfg.rate_hz
            else:
                try:
                    stamp = os.stat(path).st_mtime
                except OSError:
                    stamp = math.nan
            try:
                image = cv2.imread(str(path), flags)
            except Exception:  # noqa: BLE001
                image = None
            if image is None:
                self._count("corrupt", f"cannot read {path.name}")
                self._count("corrupt_unreadable")
                with self._lock:
                    self._seq += 1
                continue
            if image.ndim == 3 and image.shape[2] == 4:
                image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
            frame = self._accept(image, stamp)
            if frame is not None:
                return frame
        return None


# --------------------------------------------------------------------------------------------
# In-process queue (the simulator pushes)
# --------------------------------------------------------------------------------------------


class QueueCameraConfig(StrictModel):
    """Frames pushed in process (a simulator)."""

    kind: Literal["queue"] = "queue"
    queue_size: int = Field(4, gt=0, le=10000, description="frames kept; the oldest are dropped first")
    mono8: bool = Field(False, description="convert colour frames to mono8")


class QueueCamera(CameraSource):
    name = "queue"

    def __init__(self, cfg: QueueCameraConfig | None = None, expected_size: tuple[int, int] | None = None):
        cfg = cfg or QueueCameraConfig()
        super().__init__(expected_size, cfg.mono8)
        self.cfg = cfg
        self._queue: collections.deque[CameraFrame] = collections.deque()

    def push(self, frame: CameraFrame) -> bool:
        """Queue a frame (stamp, seq and source kept); False if it is corrupt (counted, dropped).
        Thread-safe: the simulator may push from its own thread."""
        image = self._checked(frame.image, frame.stamp_s)
        with self._lock:
            self._counts["pushed"] += 1
            if image is None:
                return False
            if len(self._queue) >= self.cfg.queue_size:
                self._queue.popleft()
                self._counts["dropped"] += 1
            self._queue.append(CameraFrame(float(frame.stamp_s), image, int(frame.seq), frame.source or self.name))
            self._seq = max(self._seq, int(frame.seq) + 1)
        return True

    def push_image(self, image: np.ndarray, stamp_s: float) -> bool:
        """Queue an image taken at ``stamp_s`` (s); the source numbers it (seq)."""
        with self._lock:
            seq = self._seq
        return self.push(CameraFrame(stamp_s=stamp_s, image=image, seq=seq, source=self.name))

    def read(self) -> CameraFrame | None:
        with self._lock:
            if not self._queue:
                return None
            self._counts["frames"] += 1
            return self._queue.popleft()


CameraSourceConfig = Annotated[Union[VideoCaptureConfig, FolderCameraConfig, QueueCameraConfig],
                               Field(discriminator="kind")]


def make_camera(cfg, expected_size: tuple[int, int] | None = None, clock=time.time) -> CameraSource:
    """The source for ``cfg`` (a ``CameraSourceConfig``); expected_size: (width, height) px of good
    frames, normally the calibration's ``size``; clock: the caller's clock for live stamps."""
    if isinstance(cfg, VideoCaptureConfig):
        return VideoCaptureCamera(cfg, expected_size, clock)
    if isinstance(cfg, FolderCameraConfig):
        return FolderCamera(cfg, expected_size)
    if isinstance(cfg, QueueCameraConfig):
        return QueueCamera(cfg, expected_size)
    raise TypeError(f"not a camera config: {type(cfg).__name__}")
