"""The device interfaces: :class:`Camera`, :class:`Projector` and :class:`Rig`.

Each public method enforces the contract (the device is open, the image has the right shape, a
move lies inside the soft limits, counters advance) and then calls a ``_do_*`` method that a
backend implements, so no backend can forget a check. Devices are opened and closed explicitly
(or used as context managers); nothing happens in ``__del__``.

Units at this boundary: rotary rig axes in degrees, linear axes in mm, feeds in units/min,
exposure in ms, times in seconds on the :func:`time.monotonic` clock.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Self

import numpy as np

from labtool.errors import DeviceError, NotConnected, ShapeError

from .axes import AxisConfig, RigStatus, axis_named, check_feed, check_target


class Device(ABC):
    """Open/close state shared by every device. ``name`` is used in every error message."""

    kind = "device"

    def __init__(self, name: str) -> None:
        self.name = name
        self._is_open = False

    @property
    def is_open(self) -> bool:
        """Whether the device is open (a lost connection closes it)."""
        return self._is_open

    def open(self) -> Self:
        """Open the device (a no-op when already open); returns ``self``."""
        if not self._is_open:
            self._do_open()
            self._is_open = True
        return self

    def close(self) -> None:
        """Release the device. Idempotent; the device may be opened again afterwards."""
        if self._is_open:
            self._is_open = False
            self._do_close()

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _require_open(self) -> None:
        if not self._is_open:
            raise NotConnected(f"{self.kind} {self.name} is not open", advice="call open() first")

    def _mark_lost(self) -> None:
        """Backends call this when the connection is gone, so later calls raise NotConnected."""
        self._is_open = False

    @abstractmethod
    def _do_open(self) -> None: ...

    @abstractmethod
    def _do_close(self) -> None: ...


# ---------------------------------------------------------------------------------------------
# Camera


@dataclass
class CameraFrame:
    """One grabbed image.

    image: ``uint8``/``uint16`` array, (H, W) grey or (H, W, 3) RGB.
    timestamp: :func:`time.monotonic` seconds when the grab returned.
    index: 0-based count of frames grabbed since the camera was created.
    metadata: at least ``exposure_ms`` and ``gain`` (the backend's gain: dB for ``sim``, driver
        units for ``opencv``, ``None`` when unknown); the sim camera adds ``truth`` (the
        :class:`labtool.sim.FrameTruth`), ``rig_axes`` and ``projector_frame``.
    """

    image: np.ndarray
    timestamp: float
    index: int
    metadata: dict[str, Any] = field(default_factory=dict)


class Camera(Device):
    """A camera: ``open``, ``grab``, exposure and gain where supported, ``close``.

    Backends implement ``_do_open``, ``_do_close``, ``_do_grab`` and optionally
    ``_do_set_exposure`` / ``_do_set_gain``. ``stale_frames`` is how many frames a caller must
    discard after the scene changed (frames already buffered by the driver; 0 for ``sim``).
    """

    kind = "camera"
    stale_frames = 0

    def __init__(self, name: str, *, timeout_s: float = 2.0) -> None:
        super().__init__(name)
        self.timeout_s = float(timeout_s)
        self.frames_grabbed = 0
        self.exposure_ms: float | None = None
        self.gain: float | None = None

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` in pixels (needs the camera open)."""
        self._require_open()
        return self._do_resolution()

    def grab(self, timeout_s: float | None = None) -> CameraFrame:
        """Grab the next frame.

        Raises :class:`NotConnected` when closed, :class:`DeviceTimeout` when no frame arrives
        within ``timeout_s`` (default ``self.timeout_s``), :class:`DeviceError` for a dropped frame.
        """
        self._require_open()
        image, meta = self._do_grab(self.timeout_s if timeout_s is None else float(timeout_s))
        image = np.asarray(image)
        if image.dtype not in (np.uint8, np.uint16) or image.ndim not in (2, 3):
            raise DeviceError(f"camera {self.name} returned a {image.dtype} image of shape {image.shape}")
        metadata = {"exposure_ms": self.exposure_ms, "gain": self.gain, **meta}
        frame = CameraFrame(image, time.monotonic(), self.frames_grabbed, metadata)
        self.frames_grabbed += 1
        return frame

    def set_exposure(self, exposure_ms: float) -> None:
        """Set the exposure time (ms, > 0). :class:`DeviceError` if the backend cannot."""
        self._require_open()
        if not exposure_ms > 0:
            raise DeviceError(f"camera {self.name}: exposure must be positive, got {exposure_ms} ms")
        self._do_set_exposure(float(exposure_ms))
        self.exposure_ms = float(exposure_ms)

    def set_gain(self, gain: float) -> None:
        """Set the gain (backend units, see :class:`CameraFrame`). :class:`DeviceError` if unsupported."""
        self._require_open()
        self._do_set_gain(float(gain))
        self.gain = float(gain)

    @abstractmethod
    def _do_grab(self, timeout_s: float) -> tuple[np.ndarray, dict[str, Any]]: ...

    @abstractmethod
    def _do_resolution(self) -> tuple[int, int]: ...

    def _do_set_exposure(self, exposure_ms: float) -> None:
        raise DeviceError(f"camera {self.name} does not support setting the exposure")

    def _do_set_gain(self, gain: float) -> None:
        raise DeviceError(f"camera {self.name} does not support setting the gain")


# ---------------------------------------------------------------------------------------------
# Projector


class Projector(Device):
    """A projector or display showing full-screen images.

    :meth:`show` returns only once the image is on screen and has settled for ``settle_s``; it
    then increments :attr:`frame_counter` and records :attr:`shown_at`. Callers synchronise a
    capture with a pattern by keeping the counter ``n = show(img)`` and accepting only frames
    whose ``timestamp >= projector.shown_at`` after discarding ``camera.stale_frames`` (see
    :func:`devices.sweep.capture_pattern`); the sim camera also stamps each frame with the
    ``projector_frame`` it saw, which must equal ``n``.
    """

    kind = "projector"

    def __init__(self, name: str, *, settle_s: float = 0.0) -> None:
        super().__init__(name)
        self.settle_s = float(settle_s)
        self.frame_counter = 0
        self.shown_at: float | None = None
        self.last_image: np.ndarray | None = None

    @property
    def resolution(self) -> tuple[int, int]:
        """``(width, height)`` of the output in pixels (needs the projector open)."""
        self._require_open()
        return self._do_resolution()

    def show(self, image: np.ndarray) -> int:
        """Show ``image`` (H, W) or (H, W, 3) ``uint8`` at the projector's resolution, wait until
        it is on screen plus ``settle_s``; returns the new :attr:`frame_counter`."""
        self._require_open()
        image = np.asarray(image)
        w, h = self.resolution
        if image.shape not in ((h, w), (h, w, 3)):
            raise ShapeError(
                f"projector {self.name}: expected an image of shape ({h}, {w}) or ({h}, {w}, 3), "
                f"got {image.shape}"
            )
        if image.dtype != np.uint8:
            raise ShapeError(f"projector {self.name}: expected a uint8 image, got {image.dtype}")
        image = image.copy()
        image.setflags(write=False)
        self._do_show(image, self.frame_counter + 1)
        if self.settle_s > 0:
            time.sleep(self.settle_s)
        self.frame_counter += 1
        self.shown_at = time.monotonic()
        self.last_image = image
        return self.frame_counter

    def black(self) -> int:
        """Show an all-black frame (see :meth:`show`)."""
        w, h = self.resolution
        return self.show(np.zeros((h, w), np.uint8))

    @abstractmethod
    def _do_show(self, image: np.ndarray, counter: int) -> None:
        """Put ``image`` (read-only) on screen and return once it is displayed."""

    @abstractmethod
    def _do_resolution(self) -> tuple[int, int]: ...


# ---------------------------------------------------------------------------------------------
# Rig


class Rig(Device):
    """A motorised turntable, gimbal or stage with 1 to 3 axes.

    The public methods check the open state, homing and the soft limits of every axis before the
    backend's ``_do_move_to`` is called; :meth:`stop` may be called from any thread at any time.
    """

    kind = "rig"

    def __init__(self, name: str, axes: tuple[AxisConfig, ...], *, require_homing: bool = True) -> None:
        super().__init__(name)
        if not 1 <= len(axes) <= 3 or len({a.name for a in axes}) != len(axes):
            raise DeviceError(f"rig {name}: needs 1 to 3 distinct axes, got {[a.name for a in axes]}")
        self.axes = tuple(axes)
        self.require_homing = require_homing
        self.homed = False
        self._stop_generation = 0
        self._stop_lock = threading.RLock()
        self._move_lock = threading.Lock()

    def axis(self, name: str) -> AxisConfig:
        """The configuration of axis ``name``; :class:`LimitViolation` for an unknown axis."""
        return axis_named(self.name, self.axes, name)

    def check_target(self, target: Mapping[str, float]) -> dict[str, float]:
        """Validate an absolute target (axis units) against the soft limits without moving; returns
        it rounded to each axis' resolution. Works on a closed rig (dry runs). See
        :func:`devices.axes.check_target`."""
        return check_target(self.name, self.axes, target)

    def check_feed(self, target: Mapping[str, float], feed: float | None) -> float | None:
        """The feed (units/min) for a move of the ``target`` axes (see :func:`devices.axes.check_feed`)."""
        return check_feed(self.name, self.axes, target, feed)

    def home(self, timeout_s: float | None = None) -> dict[str, float]:
        """Run the homing cycle; returns the position after homing (axis units)."""
        self._require_open()
        with self._move_lock:
            self.homed = False
            pos = self._do_home(timeout_s)
            self.homed = True
            return pos

    def move_to(
        self, target: Mapping[str, float], *, feed: float | None = None, timeout_s: float | None = None
    ) -> dict[str, float]:
        """Move to the absolute ``target`` (axis units), wait until the controller is idle there;
        returns the reported position. Limits are checked before anything is sent."""
        self._require_open()
        if self.require_homing and not self.homed:
            raise DeviceError(f"rig {self.name} is not homed", advice="call home() first")
        tgt = self.check_target(target)
        f = self.check_feed(tgt, feed)
        with self._move_lock:
            return self._do_move_to(tgt, f, timeout_s, self._stop_generation)

    def move_by(
        self, delta: Mapping[str, float], *, feed: float | None = None, timeout_s: float | None = None
    ) -> dict[str, float]:
        """Move by ``delta`` relative to the reported position; the resulting absolute target is
        checked against the limits (and commanded as an absolute move)."""
        names = [self.axis(k).name for k in delta]  # unknown axes: LimitViolation
        pos = self.position()
        target = {k: pos[k] + float(delta[k]) for k in names}
        return self.move_to(target, feed=feed, timeout_s=timeout_s)

    def status(self) -> RigStatus:
        """The controller's state and position."""
        self._require_open()
        return self._do_status()

    def position(self) -> dict[str, float]:
        """The reported position of every axis (axis units)."""
        return self.status().position

    def stop(self) -> None:
        """Stop all motion now (thread-safe; a move in progress raises :class:`Cancelled`).

        The stop counter moves and the backend's stop sequence is sent under ``_stop_lock``, so
        a moving thread that sees the counter change can wait (by taking the lock) until the
        whole sequence is out before it touches the connection again."""
        with self._stop_lock:
            self._stop_generation += 1
            if self._is_open:
                self._do_stop()

    def _stopped_since(self, generation: int) -> bool:
        return self._stop_generation != generation

    @abstractmethod
    def _do_home(self, timeout_s: float | None) -> dict[str, float]: ...

    @abstractmethod
    def _do_move_to(
        self, target: dict[str, float], feed: float | None, timeout_s: float | None, generation: int
    ) -> dict[str, float]: ...

    @abstractmethod
    def _do_status(self) -> RigStatus: ...

    @abstractmethod
    def _do_stop(self) -> None: ...
