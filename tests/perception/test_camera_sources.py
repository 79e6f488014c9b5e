"""uav_agent.perception.camera: folder, VideoCapture and queue sources behind one interface;
capture stamps and seq; corrupt frames skipped and counted, never raised."""

import os
import threading

import cv2
import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from uav_agent.perception.camera import (CameraSourceConfig, FolderCamera, FolderCameraConfig, QueueCamera,
                                         QueueCameraConfig, VideoCaptureCamera, VideoCaptureConfig, make_camera)
from uav_agent.perception.types import CameraFrame

SIZE = (64, 48)  # (width, height)


def _img(value, size=SIZE, colour=False):
    img = np.full((size[1], size[0]), value, np.uint8)
    img[5:10, 5:10] = 255 - value
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if colour else img


def _drain(cam, limit=100):
    out = []
    for _ in range(limit):
        f = cam.read()
        if f is None:
            break
        out.append(f)
    return out


def test_configs_are_a_discriminated_union(tmp_path):
    ta = TypeAdapter(CameraSourceConfig)
    assert isinstance(ta.validate_python({"kind": "video", "source": "0"}), VideoCaptureConfig)
    assert isinstance(ta.validate_python({"kind": "folder", "path": str(tmp_path)}), FolderCameraConfig)
    assert isinstance(ta.validate_python({"kind": "queue"}), QueueCameraConfig)
    for bad in ({"kind": "usb"}, {"kind": "queue", "queue_size": 0}, {"kind": "folder", "path": str(tmp_path / "x")},
                {"kind": "video", "fps": float("inf")}, {"kind": "queue", "size": 3}):
        with pytest.raises(ValidationError):
            ta.validate_python(bad)


def test_folder_source_sorted_rate_stamps_and_corrupt_files(tmp_path):
    for i, v in enumerate((10, 20, 30, 40)):
        cv2.imwrite(str(tmp_path / f"frame_{i:03d}.png"), _img(v))
    (tmp_path / "frame_001b.png").write_bytes(b"not a png")          # unreadable
    cv2.imwrite(str(tmp_path / "frame_002b.png"), _img(99, (32, 24)))  # wrong size
    cv2.imwrite(str(tmp_path / "frame_003b.jpg"), _img(50, colour=True))
    (tmp_path / "notes.txt").write_text("ignored")
    cam = make_camera(FolderCameraConfig(path=str(tmp_path), rate_hz=10.0, start_s=100.0), expected_size=SIZE)
    frames = _drain(cam)
    assert [f.image[0, 0] for f in frames[:2]] == [10, 20]
    assert len(frames) == 5 and cam.finished and cam.read() is None
    # sorted: 000, 001, 001b (bad), 002, 002b (bad), 003, 003b; the i-th file at start + i / rate
    assert [f.stamp_s for f in frames] == pytest.approx([100.0, 100.1, 100.3, 100.5, 100.6])
    assert [f.seq for f in frames] == [0, 1, 3, 5, 6]  # gaps where files were skipped
    assert frames[-1].image.shape == (48, 64, 3)       # colour kept (mono8 off)
    c = cam.counters()
    assert c["frames"] == 5 and c["corrupt"] == 2 and c["corrupt_unreadable"] == 1 and c["corrupt_size"] == 1


def test_folder_source_mtime_stamps_mono8_and_loop(tmp_path):
    for i in range(3):
        p = tmp_path / f"{i}.png"
        cv2.imwrite(str(p), _img(10 * i, colour=True))
        os.utime(p, (1_700_000_000 + i, 1_700_000_000 + 5 * i))
    cam = FolderCamera(FolderCameraConfig(path=str(tmp_path), stamps="mtime", mono8=True, loop=True))
    frames = [cam.read() for _ in range(7)]
    assert [f.stamp_s for f in frames[:3]] == [1_700_000_000, 1_700_000_005, 1_700_000_010]
    assert all(f.image.ndim == 2 for f in frames) and [f.seq for f in frames] == list(range(7))
    assert frames[3].image[0, 0] == frames[0].image[0, 0]  # looped


def test_folder_source_on_an_empty_folder(tmp_path):
    cam = FolderCamera(FolderCameraConfig(path=str(tmp_path)))
    assert cam.read() is None and cam.finished


def _write_video(path, n, size=SIZE):
    for fourcc in ("MJPG", "XVID", "mp4v"):
        w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30.0, size)
        if w.isOpened():
            for i in range(n):
                w.write(_img(10 + 20 * i, size, colour=True))
            w.release()
            if cv2.VideoCapture(str(path)).isOpened():
                return True
    return False


def test_video_file_source_stamps_at_grab_on_the_callers_clock(tmp_path):
    path = tmp_path / "clip.avi"
    if not _write_video(path, 6):
        pytest.skip("no video codec in this OpenCV build")
    ticks = iter(np.arange(1000.0, 2000.0, 0.5))
    cam = make_camera(VideoCaptureConfig(source=str(path), stamp_offset_s=0.1, mono8=True),
                      expected_size=SIZE, clock=lambda: float(next(ticks)))
    frames = _drain(cam)
    assert len(frames) == 6 and cam.finished and cam.read() is None
    assert [f.stamp_s for f in frames] == pytest.approx([999.9 + 0.5 * i for i in range(6)])
    assert [f.seq for f in frames] == list(range(6)) and frames[0].image.shape == (48, 64)
    assert abs(int(frames[2].image[20, 40]) - 50) < 12  # the third frame's grey level, through the codec
    cam.close()


def test_video_frames_of_the_wrong_size_are_skipped(tmp_path):
    path = tmp_path / "clip.avi"
    if not _write_video(path, 3, (32, 24)):
        pytest.skip("no video codec in this OpenCV build")
    cam = VideoCaptureCamera(VideoCaptureConfig(source=str(path)), expected_size=SIZE)
    assert _drain(cam) == [] and cam.counters()["corrupt"] == 3 and cam.counters()["corrupt_size"] == 3


def test_a_live_source_that_does_not_open_is_retried_not_raised():
    cam = VideoCaptureCamera(VideoCaptureConfig(source="97", api="v4l2", reopen_interval_s=0.01))
    assert not cam.is_open and cam.read() is None
    assert cam.counters()["open_errors"] >= 1 and not cam.finished
    cam.close()


def test_queue_source_keeps_stamps_and_drops_the_oldest():
    cam = make_camera(QueueCameraConfig(queue_size=2), expected_size=SIZE)
    assert cam.read() is None
    for i in range(3):
        assert cam.push(CameraFrame(stamp_s=0.1 * i, image=_img(i), seq=i, source="sim"))
    frames = _drain(cam)
    assert [f.seq for f in frames] == [1, 2] and [f.stamp_s for f in frames] == [0.1, 0.2]
    assert frames[0].source == "sim"
    c = cam.counters()
    assert c["pushed"] == 3 and c["dropped"] == 1 and c["frames"] == 2


@pytest.mark.parametrize("bad", [np.zeros((48, 64), np.float32), np.zeros((0, 64), np.uint8),
                                 np.zeros((24, 32), np.uint8), np.zeros((48, 64, 4), np.uint8), None])
def test_queue_source_skips_corrupt_frames(bad):
    cam = QueueCamera(expected_size=SIZE)
    assert not cam.push_image(bad, 1.0)
    assert cam.push_image(_img(5), 2.0)
    frames = _drain(cam)
    assert len(frames) == 1 and frames[0].seq == 1 and cam.counters()["corrupt"] == 1
    assert not cam.push_image(_img(5), float("nan"))


def test_queue_source_is_thread_safe():
    cam = QueueCamera(QueueCameraConfig(queue_size=10000))
    n = 2000

    def producer(k):
        for i in range(n):
            cam.push_image(_img(k), float(i))

    threads = [threading.Thread(target=producer, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    got = []
    while True:
        f = cam.read()
        if f is not None:
            got.append(f)
        elif not any(t.is_alive() for t in threads):
            break
    for t in threads:
        t.join(5.0)
    got += _drain(cam, 10 * n)
    assert len(got) == 3 * n and cam.counters()["pushed"] == 3 * n
