"""The ``opencv`` camera: :class:`cv2.VideoCapture` on a V4L2 device or a stream.

``source`` is a device index (``0`` or ``"0"``), a device path (``/dev/video0``, opened with
V4L2) or anything FFmpeg opens (``rtsp://...``, ``http://...``, a video file). A failed read
(a dropped frame, an unplugged camera, a stream that stalled) makes the backend reopen the source
once and try again; if that fails too the grab raises :class:`DeviceTimeout` when the time
budget ran out, else :class:`DeviceError`.

Exposure is given in ms and converted to the V4L2 unit (100 us) with auto exposure switched off;
gain is passed through in the driver's units. A backend that refuses a setting raises
:class:`DeviceError`. ``cv2`` is imported when the camera is opened.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from labtool.errors import DeviceError, DeviceTimeout

from .base import Camera


class OpenCVCamera(Camera):
    """A camera read through OpenCV.

    Parameters
    ----------
    source: device index, device path or stream URL.
    width, height, fps: requested capture format (None = the driver's default).
    grey: convert frames to greyscale (calibration works on grey images); else RGB.
    timeout_s: grab time budget (also set as FFmpeg's open/read timeout for streams).
    stale_frames: frames the driver buffers, to discard after the scene changed.
    """

    def __init__(
        self,
        source: int | str = 0,
        *,
        name: str | None = None,
        width: int | None = None,
        height: int | None = None,
        fps: float | None = None,
        grey: bool = True,
        timeout_s: float = 2.0,
        stale_frames: int = 2,
    ) -> None:
        super().__init__(name or f"opencv:{source}", timeout_s=timeout_s)
        self.source: int | str = int(source) if isinstance(source, str) and source.isdigit() else source
        self.width, self.height, self.fps = width, height, fps
        self.grey = grey
        self.stale_frames = stale_frames
        self.reconnects = 0
        self._cap: Any = None
        self._size = (0, 0)

    # -- capture ----------------------------------------------------------------------------
    def _connect(self) -> None:
        import cv2

        src = self.source
        if isinstance(src, int) or str(src).startswith("/dev/video"):
            cap = cv2.VideoCapture(src, cv2.CAP_V4L2)
        else:
            ms = int(self.timeout_s * 1000)
            params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
            cap = cv2.VideoCapture(str(src), cv2.CAP_ANY, params)
        if not cap.isOpened():
            cap.release()
            raise DeviceError(f"camera {self.name}: cannot open {src}", advice="is it connected and free?")
        for prop, value in (
            (cv2.CAP_PROP_FRAME_WIDTH, self.width),
            (cv2.CAP_PROP_FRAME_HEIGHT, self.height),
            (cv2.CAP_PROP_FPS, self.fps),
        ):
            if value is not None:
                cap.set(prop, value)
        self._cap = cap
        self._size = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        if self.exposure_ms is not None:
            self._do_set_exposure(self.exposure_ms)
        if self.gain is not None:
            self._do_set_gain(self.gain)

    def _release(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def _do_open(self) -> None:
        self._connect()

    def _do_close(self) -> None:
        self._release()

    def _do_resolution(self) -> tuple[int, int]:
        return self._size

    def _read(self) -> np.ndarray | None:
        ok, img = self._cap.read() if self._cap is not None else (False, None)
        return img if ok and img is not None else None

    def _do_grab(self, timeout_s: float) -> tuple[np.ndarray, dict[str, Any]]:
        import cv2

        t0 = time.monotonic()
        img = self._read()
        if img is None:  # dropped frame or lost device: reopen once
            self._release()
            self.reconnects += 1
            try:
                self._connect()
            except DeviceError as exc:
                self._mark_lost()
                raise DeviceError(
                    f"camera {self.name}: no frame, and reconnecting failed: {exc.message}"
                ) from exc
            img = self._read()
        if img is None:
            elapsed = time.monotonic() - t0
            err = DeviceTimeout if elapsed >= timeout_s else DeviceError
            raise err(f"camera {self.name}: no frame after one reconnect ({elapsed:.2f} s)")
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY if self.grey else cv2.COLOR_BGR2RGB)
        self._size = (img.shape[1], img.shape[0])
        return img, {"source": str(self.source), "reconnects": self.reconnects}

    # -- settings ---------------------------------------------------------------------------
    def _do_set_exposure(self, exposure_ms: float) -> None:
        import cv2

        self._require_cap()
        self._cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # V4L2: 1 = manual
        if not self._cap.set(cv2.CAP_PROP_EXPOSURE, exposure_ms * 10.0):
            raise DeviceError(f"camera {self.name} does not accept an exposure of {exposure_ms:g} ms")

    def _do_set_gain(self, gain: float) -> None:
        import cv2

        self._require_cap()
        if not self._cap.set(cv2.CAP_PROP_GAIN, gain):
            raise DeviceError(f"camera {self.name} does not accept the gain {gain:g}")

    def _require_cap(self) -> None:
        if self._cap is None:
            raise DeviceError(f"camera {self.name} has no open capture")
