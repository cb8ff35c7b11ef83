"""The projector contract on every backend, and synchronised capture with the sim projector."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from contracts import ProjectorCase, ProjectorContract

from devices.camera_sim import SimCamera
from devices.projector_file import FileProjector
from devices.projector_sim import SimProjector
from devices.sweep import capture_pattern
from labtool.errors import DeviceError


class TestSimProjector(ProjectorContract):
    @pytest.fixture
    def case(self, lab):
        proj = SimProjector(lab, settle_s=0.01)

        def displayed():
            img = lab.snapshot().projector_image
            return np.rint(img * 255).astype(np.uint8)

        return ProjectorCase(proj, displayed)

    def test_the_camera_sees_the_pattern_and_its_counter(self, lab):
        cam, proj = SimCamera(lab), SimProjector(lab)
        with cam, proj:
            dark = cam.grab()
            assert dark.metadata["projector_frame"] == 0
            w, h = proj.resolution
            white = capture_pattern(cam, proj, np.full((h, w), 255, np.uint8))
            black = capture_pattern(cam, proj, np.zeros((h, w), np.uint8))
        assert white.metadata["projector_frame"] == 1 and black.metadata["projector_frame"] == 2
        uv = white.metadata["truth"].features["target/vertices"]
        x0, y0 = np.round(uv.min(0)).astype(int) - 15  # paper just outside the dodecagon
        lit, unlit, before = (int(f.image[y0, x0]) for f in (white, black, dark))
        assert lit > unlit + 30  # 0.85 paper under ambient 1 + projector 0.5 saturates
        assert abs(unlit - before) < 10

    def test_a_lab_without_projector_is_refused(self, lab):
        lab.projector = None
        with pytest.raises(DeviceError, match="no projector"):
            SimProjector(lab)


class TestFileProjector(ProjectorContract):
    @pytest.fixture
    def case(self, tmp_path):
        import cv2

        proj = FileProjector(tmp_path / "out", (64, 48))

        def displayed():
            img = cv2.imread(str(proj.path_of(proj.frame_counter)), cv2.IMREAD_UNCHANGED)
            return img[..., ::-1] if img.ndim == 3 else img

        return ProjectorCase(proj, displayed)

    def test_every_frame_is_a_numbered_png(self, tmp_path):
        with FileProjector(tmp_path / "f", (8, 6)) as proj:
            for _ in range(3):
                proj.black()
        assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [
            "frame_00001.png",
            "frame_00002.png",
            "frame_00003.png",
        ]

    def test_unwritable_folder_is_a_device_error(self, tmp_path):
        (tmp_path / "file").write_text("x")
        with pytest.raises(DeviceError, match="cannot create"):
            FileProjector(tmp_path / "file" / "sub", (8, 6)).open()


class TestWindowProjector(ProjectorContract):
    """pygame with SDL's dummy video driver (no display needed)."""

    @pytest.fixture
    def case(self, monkeypatch):
        if importlib.util.find_spec("pygame") is None:
            pytest.skip("pygame is not installed (pip install 'labtool[projector]')")
        monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
        from devices.projector_window import WindowProjector

        proj = WindowProjector(monitor=0, width=64, height=48, fullscreen=False, settle_s=0.02)
        return ProjectorCase(proj, proj.screen_image)
