"""Contract test suites that every backend of an interface must pass.

A test class inherits a contract and defines the fixture ``case`` returning the matching
``*Case`` (a closed device plus what the contract needs to observe or break it). The same test
bodies then run on every backend.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from devices.base import Camera, Projector, Rig
from labtool.errors import Cancelled, DeviceError, LabtoolError, LimitViolation, NotConnected, ShapeError

# ---------------------------------------------------------------------------------------------
# Camera


@dataclass
class CameraCase:
    """camera: a closed camera. break_next: makes the next grab fail with ``failure``.
    supports_exposure: whether ``set_exposure`` works on this backend."""

    camera: Camera
    break_next: Callable[[], None]
    failure: type[LabtoolError]
    supports_exposure: bool


class CameraContract:
    def test_needs_open(self, case: CameraCase):
        cam = case.camera
        with pytest.raises(NotConnected):
            cam.grab()
        with pytest.raises(NotConnected):
            _ = cam.resolution

    def test_frames_are_counted_stamped_and_sized(self, case: CameraCase):
        with case.camera as cam:
            w, h = cam.resolution
            frames = [cam.grab() for _ in range(3)]
        assert [f.index for f in frames] == [0, 1, 2]
        assert frames[0].timestamp <= frames[1].timestamp <= frames[2].timestamp
        for f in frames:
            assert f.image.shape[:2] == (h, w)
            assert f.image.dtype in (np.uint8, np.uint16)
            assert {"exposure_ms", "gain"} <= set(f.metadata)
        assert cam.frames_grabbed == 3

    def test_close_is_idempotent_and_reopens(self, case: CameraCase):
        cam = case.camera
        with cam:
            cam.grab()
        assert not cam.is_open
        with pytest.raises(NotConnected):
            cam.grab()
        cam.close()
        with cam:
            assert cam.grab().index == 1

    def test_failure_is_a_typed_error(self, case: CameraCase):
        with case.camera as cam:
            case.break_next()
            with pytest.raises(case.failure) as info:
                cam.grab()
        assert cam.name in str(info.value) or "image" in str(info.value)

    def test_exposure(self, case: CameraCase):
        with case.camera as cam:
            with pytest.raises(DeviceError):
                cam.set_exposure(-1.0)
            if not case.supports_exposure:
                with pytest.raises(DeviceError):
                    cam.set_exposure(5.0)
                return
            cam.set_exposure(5.0)
            assert cam.grab().metadata["exposure_ms"] == 5.0


# ---------------------------------------------------------------------------------------------
# Projector


@dataclass
class ProjectorCase:
    """projector: a closed projector. displayed: what its output shows now, as an image."""

    projector: Projector
    displayed: Callable[[], np.ndarray]


def _pattern(w: int, h: int, rgb: bool = False) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    grey = ((xx * 7 + yy * 13) % 256).astype(np.uint8)
    return np.stack([grey, 255 - grey, grey // 2], -1) if rgb else grey


def _as_shown(displayed: np.ndarray, image: np.ndarray) -> bool:
    if displayed.ndim == 3 and image.ndim == 2:
        return all(np.array_equal(displayed[..., c], image) for c in range(3))
    return np.array_equal(displayed, image)


class ProjectorContract:
    def test_needs_open(self, case: ProjectorCase):
        with pytest.raises(NotConnected):
            case.projector.show(np.zeros((2, 2), np.uint8))
        with pytest.raises(NotConnected):
            case.projector.black()

    def test_show_counts_waits_and_displays(self, case: ProjectorCase):
        with case.projector as proj:
            w, h = proj.resolution
            counters, stamps = [], []
            for rgb in (False, True):
                img = _pattern(w, h, rgb)
                t0 = time.monotonic()
                counters.append(proj.show(img))
                waited = time.monotonic() - t0
                assert waited >= proj.settle_s  # a lower bound: load only makes it longer
                stamps.append(proj.shown_at)
                assert _as_shown(case.displayed(), img)
                assert np.array_equal(proj.last_image, img)
            assert counters == [1, 2] and proj.frame_counter == 2
            assert stamps[0] < stamps[1]
            assert proj.black() == 3
            assert not case.displayed().any()

    def test_wrong_images_are_refused(self, case: ProjectorCase):
        with case.projector as proj:
            w, h = proj.resolution
            with pytest.raises(ShapeError):
                proj.show(np.zeros((h + 1, w), np.uint8))
            with pytest.raises(ShapeError):
                proj.show(np.zeros((h, w), np.float32))
            assert proj.frame_counter == 0

    def test_close_is_idempotent_and_reopens(self, case: ProjectorCase):
        proj = case.projector
        with proj:
            proj.black()
        proj.close()
        with pytest.raises(NotConnected):
            proj.black()
        with proj:
            assert proj.black() == 2


# ---------------------------------------------------------------------------------------------
# Rig


@dataclass
class RigCase:
    """rig: a closed rig. sent_targets: every motion target its controller received.
    slow_down: make the following moves take seconds."""

    rig: Rig
    sent_targets: Callable[[], list[dict[str, float]]]
    slow_down: Callable[[], None]


def _in_limits(rig: Rig, targets: list[dict[str, float]]) -> bool:
    lim = {a.name: (a.min, a.max) for a in rig.axes}
    return all(lim[n][0] <= v <= lim[n][1] for t in targets for n, v in t.items() if n in lim)


class RigContract:
    def test_needs_open_but_checks_limits_closed(self, case: RigCase):
        rig = case.rig
        a = rig.axes[0]
        assert rig.check_target({a.name: a.max}) == {a.name: a.max}
        with pytest.raises(LimitViolation):
            rig.check_target({a.name: a.max + 1})
        for call in (rig.home, rig.status, lambda: rig.move_to({a.name: a.home})):
            with pytest.raises(NotConnected):
                call()

    def test_refuses_to_move_before_homing(self, case: RigCase):
        with case.rig as rig, pytest.raises(DeviceError, match="not homed"):
            rig.move_to({rig.axes[0].name: 1.0})
        assert case.sent_targets() == []

    def test_homes_moves_and_reports(self, case: RigCase):
        with case.rig as rig:
            home = rig.home()
            assert home == {a.name: a.home for a in rig.axes}
            target = {a.name: round(a.home + 0.3 * (a.max - a.home), 3) for a in rig.axes}
            reached = rig.move_to(target)
            assert reached == pytest.approx(target, abs=1e-3)
            st = rig.status()
            assert st.state == "Idle" and st.position == pytest.approx(target, abs=1e-3)
            a = rig.axes[0]
            assert rig.move_by({a.name: -1.5})[a.name] == pytest.approx(target[a.name] - 1.5, abs=1e-3)
        assert _in_limits(case.rig, case.sent_targets())

    def test_soft_limits_are_refused_before_sending(self, case: RigCase):
        with case.rig as rig:
            rig.home()
            sent = len(case.sent_targets())
            for a in rig.axes:
                for bad in (a.max + 0.01, a.min - 0.01, float("nan")):
                    with pytest.raises(LimitViolation, match="nothing was sent"):
                        rig.move_to({a.name: bad})
                with pytest.raises(LimitViolation):
                    rig.move_to({a.name: a.home}, feed=a.max_feed * 2)
                with pytest.raises(LimitViolation):
                    rig.move_by({a.name: (a.max - a.min) + 1})
            with pytest.raises(LimitViolation):
                rig.move_to({"A": 0.0})
            with pytest.raises(LimitViolation):
                rig.move_by({"A": 1.0})
            assert len(case.sent_targets()) == sent
            assert rig.status().state == "Idle"
        assert _in_limits(case.rig, case.sent_targets())

    def test_stop_from_another_thread_cancels_the_move(self, case: RigCase):
        with case.rig as rig:
            rig.home()
            case.slow_down()
            a = rig.axes[0]
            start, goal = a.home, a.max
            timer = threading.Timer(0.25, rig.stop)
            timer.start()
            t0 = time.monotonic()
            with pytest.raises(Cancelled):
                rig.move_to({a.name: goal})
            timer.join()
            ran = time.monotonic() - t0
            assert ran >= 0.25  # it ran until the stop came (a lower bound: load only makes it longer)
            st = rig.status()
            assert st.state == "Idle"
            assert start < st.position[a.name] < goal
            back = rig.move_to({a.name: start})  # usable again, still homed
            assert back[a.name] == pytest.approx(start, abs=1e-3)

    def test_closed_rig_must_be_homed_again(self, case: RigCase):
        rig = case.rig
        with rig:
            rig.home()
        with pytest.raises(NotConnected):
            rig.position()
        with rig:
            assert not rig.homed
            with pytest.raises(DeviceError, match="not homed"):
                rig.move_to({rig.axes[0].name: 1.0})
