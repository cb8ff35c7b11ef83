"""The live camera preview: one camera shared by the engine and the preview, and the preview loop.

:class:`SharedCamera` wraps the run's camera so that the engine's grabs and the preview's grabs
never overlap (one lock). A preview grab of a deterministic camera (the sim camera seeds each
frame's noise by its grab count) puts the count back afterwards, so the frames the engine stores
are the same as in a headless run with the same seed, however often the preview looked.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from ..errors import LabtoolError
from .messages import PreviewData

PREVIEW_MAX_WIDTH = 320
"""Width (px) of the grey copy a preview frame carries; the widget downsamples it further."""


class SharedCamera:
    """A camera proxy: ``grab`` and :meth:`preview_grab` serialised; everything else (open,
    close, resolution, seed, ``frames_grabbed`` ...) reads and writes the wrapped camera.

    ``deterministic``: restore the grab counter after preview grabs (the sim camera).
    """

    def __init__(self, camera: Any, *, deterministic: bool = False) -> None:
        object.__setattr__(self, "_camera", camera)
        object.__setattr__(self, "_lock", threading.Lock())
        object.__setattr__(self, "_deterministic", deterministic)
        object.__setattr__(self, "_closed", False)

    @property
    def wrapped(self) -> Any:
        return self._camera

    def grab(self, timeout_s: float | None = None) -> Any:
        with self._lock:
            return self._camera.grab(timeout_s)

    def preview_grab(self) -> Any:
        """A frame for the preview only (not stored, not counted for a deterministic camera);
        None once :meth:`quiesce` has run (the devices are closing)."""
        with self._lock:
            if self._closed:
                return None
            count = self._camera.frames_grabbed
            try:
                return self._camera.grab()
            finally:
                if self._deterministic:
                    self._camera.frames_grabbed = count

    def quiesce(self) -> None:
        """Wait for a grab in progress to end and refuse later preview grabs (the devices close)."""
        with self._lock:
            object.__setattr__(self, "_closed", True)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)

    def __setattr__(self, name: str, value: Any) -> None:
        setattr(self._camera, name, value)


def share_camera(devices: Any) -> SharedCamera | None:
    """Replace ``devices.camera`` by a :class:`SharedCamera` (before the devices open); returns it."""
    cam = getattr(devices, "camera", None)
    if cam is None:
        return None
    cfg = getattr(devices.profile, "camera", None)
    shared = SharedCamera(cam, deterministic=getattr(cfg, "backend", "") == "sim")
    devices.camera = shared
    return shared


def preview_data(
    image: np.ndarray, *, source: str = "live", detect: bool = True, index: int | None = None
) -> PreviewData:
    """Detect the pattern in ``image`` (full resolution, unless not ``detect``) and keep a small
    grey copy for display."""
    import cv2

    from ..detect.polygon import detect_polygon, to_grey

    img = np.asarray(image)
    h, w = img.shape[:2]
    grey = to_grey(img)
    scale = min(1.0, PREVIEW_MAX_WIDTH / w)
    small = cv2.resize(
        grey, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA
    )
    small = np.clip(small, 0, 255).astype(np.uint8)
    if not detect:
        return PreviewData(small, (w, h), False, "", source=source, index=index)
    det = detect_polygon(img)
    return PreviewData(small, (w, h), det.ok, det.reason, np.asarray(det.vertices, float), source, index)


def preview_loop(
    camera: SharedCamera,
    *,
    enabled: threading.Event,
    stop: threading.Event,
    post: Callable[[PreviewData], None],
    fail: Callable[[str], None],
    interval_s: float = 0.25,
) -> None:
    """Grab, detect and ``post`` preview frames while ``enabled`` is set, until ``stop`` is set
    (call from a worker thread). A failed grab is reported through ``fail`` (once per failure
    streak) and retried after a second."""
    failing = False
    while not stop.is_set():
        if not enabled.wait(0.05):
            continue
        t0 = time.monotonic()
        try:
            frame = camera.preview_grab()
            if frame is None:  # the devices are closing
                return
            data = preview_data(frame.image)
        except LabtoolError as exc:
            if enabled.is_set() and not stop.is_set() and not failing:
                fail(f"live preview: {exc}")
            failing = True
            stop.wait(1.0)
            continue
        failing = False
        if enabled.is_set() and not stop.is_set():
            post(data)
        stop.wait(max(0.0, interval_s - (time.monotonic() - t0)))
