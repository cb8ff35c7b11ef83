"""The ``file`` projector: writes every shown frame as ``frame_<counter>.png`` (for offline use).

The counter in the name is the projector's :attr:`~devices.base.Projector.frame_counter` after
the show (1-based, 5 digits), so the files sort in the order shown. Each file is written to a
temporary name and renamed, so a reader never sees half a frame.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from labtool.errors import DeviceError

from .base import Projector


class FileProjector(Projector):
    """Writes shown frames into ``folder`` (created on open) at ``resolution`` ``(width, height)``."""

    def __init__(
        self,
        folder: str | Path,
        resolution: tuple[int, int],
        *,
        name: str | None = None,
        settle_s: float = 0.0,
    ) -> None:
        super().__init__(name or f"file:{folder}", settle_s=settle_s)
        self.folder = Path(folder).expanduser()
        self._resolution = (int(resolution[0]), int(resolution[1]))

    def path_of(self, counter: int) -> Path:
        """The file written for frame ``counter``."""
        return self.folder / f"frame_{counter:05d}.png"

    def _do_open(self) -> None:
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DeviceError(f"projector {self.name}: cannot create {self.folder}: {exc}") from exc

    def _do_close(self) -> None:
        pass

    def _do_resolution(self) -> tuple[int, int]:
        return self._resolution

    def _do_show(self, image: np.ndarray, counter: int) -> None:
        import cv2

        path = self.path_of(counter)
        tmp = path.with_name(f".{path.stem}.tmp.png")
        out = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
        if not cv2.imwrite(str(tmp), out):
            raise DeviceError(f"projector {self.name}: cannot write {tmp}")
        os.replace(tmp, path)
