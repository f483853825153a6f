"""Camera sources: image folders, VideoCapture files/devices, drops and dead cameras."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from khepera_hil.clock import SimClock
from khepera_hil.robot import CameraError, FrameDropped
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
    """Stands in for cv2.VideoCapture on a live device: a scripted list of reads."""

    def __init__(self, reads):
        self.reads = list(reads)

    def isOpened(self) -> bool:
        return True

    def read(self):
        return self.reads.pop(0) if self.reads else (False, None)

    def set(self, *_):
        return True

    def release(self) -> None:
        pass


def live(monkeypatch, reads) -> VideoCaptureSource:
    monkeypatch.setattr(sources.cv2, "VideoCapture", lambda spec: FakeCapture(reads))
    return VideoCaptureSource(0, clock=SimClock(5.0), max_failures=3)


def test_live_camera_drop_repeat_and_death(monkeypatch):
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    b = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    cam = live(monkeypatch, [(True, a), (False, None), (True, a.copy()), (True, b)])
    first = cam.read()
    assert first.index == 0 and first.t_s == 5.0
    with pytest.raises(FrameDropped, match="dropped frame 1"):
        cam.read()
    with pytest.raises(FrameDropped, match="repeated"):
        cam.read()
    assert cam.read().index == 3
    for _ in range(2):
        with pytest.raises(FrameDropped):
            cam.read()
    with pytest.raises(CameraError, match="3 times in a row"):
        cam.read()
    cam.close()
    with pytest.raises(CameraError, match="closed"):
        cam.read()
