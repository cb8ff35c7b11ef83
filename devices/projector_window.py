"""The ``window`` projector: a full-screen pygame window on a chosen monitor.

pygame is an optional extra (``pip install 'labtool[projector]'``) and is imported only when a
window projector is opened. Monitors are numbered as SDL numbers them
(``pygame.display.get_desktop_sizes()``); the window covers the chosen one at its native size
unless ``width``/``height`` are given. :meth:`show` blits the image, flips the display and
returns; the settle delay (default 0.1 s, several refreshes of a 60 Hz projector) covers the
display's latency, which the host cannot observe.

Headless tests can run it with ``SDL_VIDEODRIVER=dummy``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from labtool.errors import DeviceError

from .base import Projector


class WindowProjector(Projector):
    """A full-screen (or, with ``fullscreen=False``, windowed) output on monitor ``monitor``."""

    def __init__(
        self,
        *,
        monitor: int = 0,
        width: int | None = None,
        height: int | None = None,
        fullscreen: bool = True,
        settle_s: float = 0.1,
        name: str | None = None,
    ) -> None:
        super().__init__(name or f"window:{monitor}", settle_s=settle_s)
        self.monitor = monitor
        self.size = (width, height)
        self.fullscreen = fullscreen
        self._pg: Any = None
        self._screen: Any = None

    def _do_open(self) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        try:
            import pygame
        except ImportError as exc:
            raise DeviceError(
                "the window projector needs pygame", advice="pip install 'labtool[projector]'"
            ) from exc
        try:
            pygame.display.init()
            sizes = pygame.display.get_desktop_sizes()
            if not 0 <= self.monitor < len(sizes):
                raise DeviceError(f"projector {self.name}: no monitor {self.monitor} ({len(sizes)} found)")
            w, h = sizes[self.monitor]
            size = (self.size[0] or w, self.size[1] or h)
            flags = pygame.FULLSCREEN | pygame.NOFRAME if self.fullscreen else 0
            self._screen = pygame.display.set_mode(size, flags, display=self.monitor)
            pygame.display.set_caption("labtool projector")
            pygame.mouse.set_visible(False)
        except pygame.error as exc:
            pygame.display.quit()
            raise DeviceError(f"projector {self.name}: cannot open a window: {exc}") from exc
        except DeviceError:
            pygame.display.quit()
            raise
        self._pg = pygame

    def _do_close(self) -> None:
        if self._pg is not None:
            self._pg.display.quit()
        self._pg = self._screen = None

    def _do_resolution(self) -> tuple[int, int]:
        return self._screen.get_size()

    def _do_show(self, image: np.ndarray, counter: int) -> None:
        pg = self._pg
        rgb = np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image
        try:
            pg.surfarray.blit_array(self._screen, np.ascontiguousarray(rgb.swapaxes(0, 1)))
            pg.display.flip()
            pg.event.pump()  # keep the window responsive
        except pg.error as exc:
            raise DeviceError(f"projector {self.name}: cannot draw: {exc}") from exc

    def screen_image(self) -> np.ndarray:
        """What the window shows now, (H, W, 3) ``uint8`` RGB (read back from the display surface)."""
        self._require_open()
        return self._pg.surfarray.array3d(self._screen).swapaxes(0, 1).copy()
