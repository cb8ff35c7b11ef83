"""The ``replay`` camera: plays back a folder of images, or a recorded session, in order.

``path`` is either a folder of images (``.png``, ``.jpg``, ``.tif``, ``.bmp``, ``.pgm``, ...,
in natural sort order: ``f2`` before ``f10``) or a session folder with a ``frames/`` subfolder.
Timing is optional and read liberally from the first JSON file found among ``timing.json``,
``frames.json``, ``timestamps.json`` and ``session.json`` (in the frames folder, then its parent):

- a list of numbers (seconds, in frame order);
- an object mapping file names to seconds;
- a list of objects, or an object with a ``"frames"`` list of objects, each with a file name
  (``file``/``filename``/``name``/``path``/``image``) and a time (``t``/``time``/``timestamp``/
  ``t_s``/``time_s``).

Times are made relative to the first frame and given as ``metadata["recorded_time_s"]``; with
``realtime=True`` grabs are paced to them (a grab whose frame is due later than its timeout raises
:class:`DeviceTimeout`, and the frame stays next). An unreadable image raises :class:`ImageReadError`
with its name; the end of the recording raises :class:`DeviceError` unless ``loop=True``.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any

import numpy as np

from labtool.errors import DeviceError, DeviceTimeout, ImageReadError, InputError

from .base import Camera

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm"})
TIMING_FILES = ("timing.json", "frames.json", "timestamps.json", "session.json")
_NAME_KEYS = ("file", "filename", "name", "path", "image")
_TIME_KEYS = ("t", "time", "timestamp", "t_s", "time_s")


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def read_image(path: Path) -> np.ndarray:
    """An image file as ``uint8``/``uint16`` (H, W) grey or (H, W, 3) RGB; :class:`ImageReadError`
    naming the file if it cannot be decoded."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype not in (np.uint8, np.uint16):
        raise ImageReadError(f"cannot read the image {path}", advice="is the file complete and an image?")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


def find_frames(path: Path) -> list[Path]:
    """The image files of a replay source (see the module docstring)."""
    folder = path / "frames" if (path / "frames").is_dir() else path
    if not folder.is_dir():
        raise InputError(f"replay source {path} is not a folder")
    files = sorted((f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
    if not files:
        suffixes = ", ".join(sorted(IMAGE_SUFFIXES))
        raise InputError(f"replay source {folder} holds no images", advice=f"expected {suffixes}")
    return files


def read_timing(files: list[Path]) -> list[float] | None:
    """Recorded times (s, relative to the first frame) for ``files``, or None when no usable
    timing file is found; :class:`InputError` for a timing file that is not valid JSON."""
    folder = files[0].parent
    for candidate in [folder / n for n in TIMING_FILES] + [folder.parent / n for n in TIMING_FILES]:
        if not candidate.is_file():
            continue
        try:
            data = json.loads(candidate.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the timing file {candidate}: {exc}") from exc
        times = _times_from(data, files)
        if times is not None:
            t0 = times[0]
            return [t - t0 for t in times]
    return None


def _times_from(data: Any, files: list[Path]) -> list[float] | None:
    if isinstance(data, dict) and isinstance(data.get("frames"), list):
        data = data["frames"]
    if isinstance(data, list) and len(data) == len(files) and all(isinstance(v, int | float) for v in data):
        return [float(v) for v in data]
    by_name: dict[str, float] = {}
    if isinstance(data, dict):
        by_name = {Path(k).name: float(v) for k, v in data.items() if isinstance(v, int | float)}
    elif isinstance(data, list):
        for item in data:
            if not isinstance(item, dict):
                continue
            name = next((item[k] for k in _NAME_KEYS if isinstance(item.get(k), str)), None)
            t = next((item[k] for k in _TIME_KEYS if isinstance(item.get(k), int | float)), None)
            if name is not None and t is not None:
                by_name[Path(name).name] = float(t)
    if all(f.name in by_name for f in files):
        return [by_name[f.name] for f in files]
    return None


class ReplayCamera(Camera):
    """Replays recorded frames (see the module docstring)."""

    def __init__(
        self, path: str | Path, *, name: str | None = None, loop: bool = False, realtime: bool = False
    ) -> None:
        super().__init__(name or f"replay:{path}")
        self.path = Path(path).expanduser()
        self.loop = loop
        self.realtime = realtime
        self.files: list[Path] = []
        self.times: list[float] | None = None
        self._next = 0
        self._size: tuple[int, int] = (0, 0)
        self._t_start = 0.0

    def _do_open(self) -> None:
        self.files = find_frames(self.path)
        self.times = read_timing(self.files)
        first = read_image(self.files[0])
        self._size = (first.shape[1], first.shape[0])
        self._next = 0
        self._t_start = time.monotonic()

    def _do_close(self) -> None:
        pass

    def _do_resolution(self) -> tuple[int, int]:
        return self._size

    def _do_grab(self, timeout_s: float) -> tuple[np.ndarray, dict[str, Any]]:
        if self._next >= len(self.files):
            if not self.loop:
                raise DeviceError(f"camera {self.name}: end of the recording ({len(self.files)} frames)")
            self._next = 0
            self._t_start = time.monotonic()
        k = self._next
        self._next += 1
        meta: dict[str, Any] = {"file": str(self.files[k]), "replay_index": k}
        if self.times is not None:
            meta["recorded_time_s"] = self.times[k]
            if self.realtime:
                wait = self._t_start + self.times[k] - time.monotonic()
                if wait > timeout_s:
                    time.sleep(timeout_s)
                    self._next = k  # the frame is still to come
                    raise DeviceTimeout(
                        f"camera {self.name}: no frame within {timeout_s:g} s (the recording pauses there)"
                    )
                time.sleep(max(0.0, wait))
        return read_image(self.files[k]), meta
