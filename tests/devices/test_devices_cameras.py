"""The camera contract on every backend, and what is specific to each backend."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from contracts import CameraCase, CameraContract

from devices.camera_opencv import OpenCVCamera
from devices.camera_replay import ReplayCamera, find_frames, read_timing
from devices.camera_sim import SimCamera
from labtool.errors import DeviceError, DeviceTimeout, ImageReadError, InputError
from labtool.sim import FrameTruth


def _write_frames(folder: Path, n: int = 4, size=(40, 30), names=None) -> list[Path]:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = folder / (names[i] if names else f"img{i}.png")
        img = np.full((size[1], size[0]), 20 * i + 10, np.uint8)
        img[0, i] = 255
        cv2.imwrite(str(p), img)
        paths.append(p)
    return paths


def _corrupt(paths):
    def go():
        for p in paths:
            p.write_bytes(b"not an image")

    return go


class TestSimCamera(CameraContract):
    @pytest.fixture
    def case(self, lab):
        cam = SimCamera(lab)
        return CameraCase(cam, lambda: cam.drop_next(), DeviceTimeout, supports_exposure=True)

    def test_frames_carry_ground_truth_of_the_lab_state(self, lab):
        lab.set_axes({"X": 20.0, "Y": -10.0})
        with SimCamera(lab, seed=3) as cam:
            f = cam.grab()
        truth = f.metadata["truth"]
        assert isinstance(truth, FrameTruth)
        assert f.metadata["rig_axes"] == {"X": 20.0, "Y": -10.0}
        R, _ = lab.target_pose({"X": 20.0, "Y": -10.0})
        np.testing.assert_array_equal(truth.poses["target"][0], R)
        uv = truth.features["target/vertices"]
        assert uv.shape == (12, 2) and (uv > 0).all() and (uv[:, 0] < 320).all() and (uv[:, 1] < 240).all()
        # the dodecagon is dark ink on white paper where the truth says it is
        c = np.round(uv.mean(0)).astype(int)
        assert f.image[c[1], c[0]] < 60 < f.image[5, 5]

    def test_exposure_and_gain_scale_the_image_and_noise_is_repeatable(self, lab):
        with SimCamera(lab, seed=1) as cam:
            a = cam.grab().image.astype(float)
            cam.set_exposure(5.0)
            b = cam.grab().image.astype(float)
            cam.set_gain(6.0206)  # x2
            c = cam.grab().image.astype(float)
        assert 0.4 < b.mean() / a.mean() < 0.6
        assert abs(c.mean() - a.mean()) < 0.05 * a.mean()
        with SimCamera(lab, seed=1) as again:
            np.testing.assert_array_equal(again.grab().image, a.astype(np.uint8))


class TestReplayFolder(CameraContract):
    @pytest.fixture
    def case(self, tmp_path):
        paths = _write_frames(tmp_path / "imgs")
        return CameraCase(ReplayCamera(tmp_path / "imgs"), _corrupt(paths), ImageReadError, False)

    def test_natural_order_colour_and_end_of_recording(self, tmp_path):
        import cv2

        _write_frames(tmp_path, 3, names=["f10.png", "f2.png", "f1.png"])
        rgb = np.zeros((30, 40, 3), np.uint8)
        rgb[..., 0] = 200  # red in RGB
        cv2.imwrite(str(tmp_path / "f11.jpg"), rgb[..., ::-1])
        (tmp_path / "notes.txt").write_text("ignored")
        with ReplayCamera(tmp_path) as cam:
            names = [Path(cam.grab().metadata["file"]).name for _ in range(3)]
            last = cam.grab()
            with pytest.raises(DeviceError, match="end of the recording"):
                cam.grab()
        assert names == ["f1.png", "f2.png", "f10.png"]
        assert last.image.ndim == 3 and last.image[..., 0].mean() > 150 > last.image[..., 2].mean() + 100

    def test_loop_restarts(self, tmp_path):
        _write_frames(tmp_path, 2)
        with ReplayCamera(tmp_path, loop=True) as cam:
            idx = [cam.grab().metadata["replay_index"] for _ in range(5)]
        assert idx == [0, 1, 0, 1, 0]

    def test_unreadable_file_is_named(self, tmp_path):
        paths = _write_frames(tmp_path, 2)
        paths[1].write_bytes(b"\x89PNG broken")
        with ReplayCamera(tmp_path) as cam:
            cam.grab()
            with pytest.raises(ImageReadError, match=r"img1\.png"):
                cam.grab()

    def test_bad_sources_are_input_errors(self, tmp_path):
        with pytest.raises(InputError, match="not a folder"):
            ReplayCamera(tmp_path / "missing").open()
        with pytest.raises(InputError, match="holds no images"):
            ReplayCamera(tmp_path).open()


class TestReplaySession(CameraContract):
    """A recorded session: frames/ plus timing in a JSON file next to them."""

    @pytest.fixture
    def case(self, tmp_path):
        paths = _write_frames(tmp_path / "frames")
        (tmp_path / "session.json").write_text(
            json.dumps(
                {"frames": [{"file": f"frames/{p.name}", "t": 100 + 0.01 * i} for i, p in enumerate(paths)]}
            )
        )
        return CameraCase(ReplayCamera(tmp_path), _corrupt(paths), ImageReadError, False)

    @pytest.mark.parametrize(
        "timing",
        [
            [5.0, 5.5, 7.0],
            {"img0.png": 5.0, "img1.png": 5.5, "img2.png": 7.0},
            [
                {"name": "img0.png", "timestamp": 5},
                {"name": "img1.png", "timestamp": 5.5},
                {"path": "x/img2.png", "t_s": 7},
            ],
        ],
    )
    def test_timing_is_read_liberally(self, tmp_path, timing):
        _write_frames(tmp_path / "frames", 3)
        (tmp_path / "frames" / "timing.json").write_text(json.dumps(timing))
        assert read_timing(find_frames(tmp_path)) == [0.0, 0.5, 2.0]

    def test_unusable_timing_is_ignored_and_bad_json_reported(self, tmp_path):
        _write_frames(tmp_path / "frames", 3)
        (tmp_path / "frames.json").write_text(json.dumps({"unrelated": True}))
        assert read_timing(find_frames(tmp_path)) is None
        (tmp_path / "frames" / "timing.json").write_text("{broken")
        with pytest.raises(InputError, match=r"timing\.json"):
            read_timing(find_frames(tmp_path))

    def test_realtime_replay_follows_the_recorded_timing(self, tmp_path):
        _write_frames(tmp_path / "frames", 3)
        (tmp_path / "timing.json").write_text(json.dumps([0.0, 0.05, 0.6]))
        with ReplayCamera(tmp_path, realtime=True) as cam:
            a, b = cam.grab(), cam.grab()
            assert 0.04 < b.timestamp - a.timestamp < 0.3
            assert b.metadata["recorded_time_s"] == 0.05
            with pytest.raises(DeviceTimeout, match=r"no frame within 0\.1 s"):
                cam.grab(timeout_s=0.1)
            c = cam.grab(timeout_s=2.0)  # the frame was still to come
        assert c.metadata["replay_index"] == 2


def _video(path: Path, n: int = 5) -> Path:
    import cv2

    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for i in range(n):
        vw.write(np.full((48, 64, 3), 40 * i, np.uint8))
    vw.release()
    return path


class TestOpenCVOnAVideoFile(CameraContract):
    """The opencv backend reading a stream (a video file through FFmpeg): the real code path
    without a camera."""

    @pytest.fixture
    def case(self, tmp_path):
        path = _video(tmp_path / "stream.avi")
        cam = OpenCVCamera(str(path), timeout_s=1.0)

        def unplug():
            cam._cap.release()  # the stream dies ...
            os.remove(path)  # ... and cannot be reopened

        return CameraCase(cam, unplug, DeviceError, supports_exposure=False)

    def test_a_failed_read_reconnects_once(self, tmp_path):
        cam = OpenCVCamera(str(_video(tmp_path / "v.avi", 3)), grey=True)
        with cam:
            frames = [cam.grab() for _ in range(4)]  # the 4th read fails: reopen, read again
        assert cam.reconnects == 1 and frames[3].metadata["reconnects"] == 1
        assert frames[0].image.ndim == 2 and frames[3].image.mean() == pytest.approx(
            frames[0].image.mean(), abs=2
        )
        assert frames[2].image.mean() > frames[1].image.mean() + 20

    def test_gives_up_when_reconnecting_fails(self, tmp_path):
        path = _video(tmp_path / "v.avi", 1)
        with OpenCVCamera(str(path)) as cam:
            cam.grab()
            os.remove(path)
            with pytest.raises(DeviceError, match="reconnecting failed"):
                cam.grab()
        assert not cam.is_open

    def test_cannot_open_is_a_device_error(self, tmp_path):
        with pytest.raises(DeviceError, match="cannot open"):
            OpenCVCamera(str(tmp_path / "none.avi")).open()


class TestOpenCVDevice(CameraContract):
    """A real V4L2 camera, when one is plugged in."""

    @pytest.fixture
    def case(self):
        if not Path("/dev/video0").exists():
            pytest.skip("no V4L2 camera at /dev/video0")
        cam = OpenCVCamera("/dev/video0")

        def unplug():
            cam._cap.release()
            cam.source = "/dev/video-unplugged"

        return CameraCase(cam, unplug, DeviceError, supports_exposure=True)
