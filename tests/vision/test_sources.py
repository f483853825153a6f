"""Camera sources: image folders, VideoCapture files/devices, drops and dead cameras."""

from __future__ import annotations

import queue
import threading
import time

import cv2
import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import CameraError, Frame, FrameDropped, FrameSource
from vision import sources
from vision.sources import EndOfStream, ImageFolderSource, VideoCaptureSource, open_source


def write_images(folder, n: int) -> list:
    folder.mkdir(exist_ok=True)
    paths = []
    for i in range(n):
        image = np.full((48, 64, 3), 20 * i, np.uint8)
        path = folder / f"img{i:02d}.png"
        cv2.imwrite(str(path), image)
        paths.append(path)
    return paths


def test_folder_gives_images_in_name_order_then_ends(tmp_path):
    write_images(tmp_path / "shots", 3)
    (tmp_path / "shots" / "notes.txt").write_text("not an image")
    with open_source(str(tmp_path / "shots")) as src:
        frames = [src.read() for _ in range(3)]
        with pytest.raises(EndOfStream):
            src.read()
    assert [f.index for f in frames] == [0, 1, 2]
    assert [int(f.image[0, 0, 0]) for f in frames] == [0, 20, 40]
    assert frames[1].t_s == pytest.approx(1 / 30)


def test_unreadable_image_is_a_dropped_frame_not_a_repeat(tmp_path):
    paths = write_images(tmp_path, 2)
    broken = tmp_path / "img00b.png"
    broken.write_bytes(b"not a png")
    src = ImageFolderSource([paths[0], broken, paths[1]])
    assert src.read().index == 0
    with pytest.raises(FrameDropped, match="img00b"):
        src.read()
    assert src.read().index == 2


def test_open_source_dispatch_and_errors(tmp_path):
    paths = write_images(tmp_path, 2)
    assert isinstance(open_source(str(paths[0])), ImageFolderSource)
    assert isinstance(open_source([str(p) for p in paths]), ImageFolderSource)
    assert len(open_source(str(tmp_path / "img*.png")).paths) == 2
    with pytest.raises(CameraError, match="no camera"):
        open_source(str(tmp_path / "nothing-here"))
    with pytest.raises(CameraError, match="no files match"):
        open_source(str(tmp_path / "*.jpg"))
    with pytest.raises(CameraError, match="no such image"):
        ImageFolderSource([tmp_path / "gone.png"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(CameraError, match="holds no images"):
        open_source(str(tmp_path / "empty"))
    with pytest.raises(CameraError, match="cannot open camera"):
        open_source("97")  # no such device


def test_video_file_frames_use_the_file_timestamps(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG/AVI")
    for i in range(4):
        writer.write(np.full((48, 64, 3), 50 * i, np.uint8))
    writer.release()
    with open_source(str(path)) as src:
        assert isinstance(src, VideoCaptureSource)
        frames = [src.read() for _ in range(4)]
        with pytest.raises(EndOfStream):
            src.read()
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert frames[2].t_s == pytest.approx(0.2, abs=1e-6)
    assert abs(int(frames[3].image.mean()) - 150) < 3


class FakeCapture:
    """Stands in for cv2.VideoCapture on a live device: each read waits for the next scripted
    (ok, image) like a camera waits for its next exposure."""

    def __init__(self) -> None:
        self.frames: queue.Queue = queue.Queue()
        self.unplugged = threading.Event()  # from now on every read fails at once
        self.released = threading.Event()

    def isOpened(self) -> bool:
        return True

    def read(self):
        while not self.unplugged.is_set():
            try:
                return self.frames.get(timeout=0.05)
            except queue.Empty:
                continue
        return False, None

    def set(self, *_):
        return True

    def release(self) -> None:
        self.released.set()


def live(monkeypatch, **kwargs) -> tuple[VideoCaptureSource, FakeCapture]:
    fake = FakeCapture()
    monkeypatch.setattr(sources.cv2, "VideoCapture", lambda spec: fake)
    cam = VideoCaptureSource(0, clock=SimClock(5.0), frame_timeout_s=0.2, **kwargs)
    return cam, fake


def noise(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, (48, 64, 3), dtype=np.uint8)


def wait_until(done, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_live_camera_gives_the_newest_frame_not_a_queued_one(monkeypatch):
    cam, fake = live(monkeypatch)
    images = [noise(i) for i in range(4)]
    for image in images[:3]:  # three frames arrive while nobody reads
        fake.frames.put((True, image))
    wait_until(lambda: cam._grabber.grabbed == 3 and fake.frames.empty())
    newest = cam.read()
    assert newest.index == 2 and np.array_equal(newest.image, images[2]) and newest.t_s == 5.0
    with pytest.raises(FrameDropped, match=r"no new frame in 0\.2 s"):
        cam.read()  # never the same frame twice
    fake.frames.put((True, images[3]))
    assert cam.read().index == 3
    fake.unplugged.set()
    cam.close()
    assert fake.released.wait(2.0)  # the capture is released when its reader stops
    with pytest.raises(CameraError, match="closed"):
        cam.read()


def test_live_camera_repeat_is_dropped_and_silence_or_failures_mean_it_is_gone(monkeypatch):
    cam, fake = live(monkeypatch, max_failures=3)
    a = noise(0)
    fake.frames.put((True, a))
    assert cam.read().index == 0
    fake.frames.put((True, a.copy()))
    with pytest.raises(FrameDropped, match="repeated"):
        cam.read()
    fake.frames.put((True, noise(1)))
    assert cam.read().index == 2  # a fresh frame resets the count
    for _ in range(2):
        with pytest.raises(FrameDropped, match="no new frame"):
            cam.read()
    with pytest.raises(CameraError, match=r"no new frame in 0\.6 s"):
        cam.read()
    fake.unplugged.set()  # every read fails now: the camera is gone, said at once
    wait_until(lambda: cam._grabber.dead)
    with pytest.raises(CameraError, match="3 times in a row"):
        cam.read()
    cam.close()
    assert fake.released.wait(2.0)


class Stamped(FrameSource):
    """Frames whose grey level says when they were rendered (one level per 20 ms)."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.n = 0

    def level_now(self) -> float:
        return (time.monotonic() - self.t0) / 0.02

    def read(self) -> Frame:
        self.n += 1
        image = np.full((240, 320, 3), round(self.level_now()) % 250, np.uint8)
        image[0, 0] = self.n % 256  # no two frames alike
        return Frame(image, 0.0, self.n)

    def close(self) -> None:
        pass


def test_a_stream_read_once_in_a_while_gives_a_fresh_frame_not_a_queued_one():
    from sim.mjpeg import MjpegServer

    source = Stamped()
    with MjpegServer(source, 0, fps=30) as server, open_source(server.url) as camera:
        for _ in range(3):
            time.sleep(0.5)  # meanwhile the server streams ~15 frames into the socket
            image = camera.read().image
            age_s = (source.level_now() - float(np.median(image))) * 0.02
            assert age_s < 0.5  # queued frames were 0.5 s, 1 s, 1.5 s behind (the time slept)
