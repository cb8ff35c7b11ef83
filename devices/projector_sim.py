"""The ``sim`` projector: puts each shown image into the simulated lab, atomically.

:meth:`SimLab.show` replaces the lab's projector image and frame counter under the lab's lock, so
every sim camera frame is rendered under exactly one pattern and says which
(``metadata["projector_frame"]``). There is nothing to settle, so ``settle_s`` defaults to 0.
"""

from __future__ import annotations

import numpy as np

from labtool.errors import DeviceError

from .base import Projector
from .sim_lab import SimLab


class SimProjector(Projector):
    """The projector of ``lab`` (its :class:`~devices.sim_lab.ProjectorSetup` gives the resolution)."""

    def __init__(self, lab: SimLab, *, name: str = "sim", settle_s: float = 0.0) -> None:
        super().__init__(name, settle_s=settle_s)
        if lab.projector is None:
            raise DeviceError(f"projector {name}: the simulated lab has no projector configured")
        self.lab = lab

    def _do_open(self) -> None:
        pass

    def _do_close(self) -> None:
        pass

    def _do_resolution(self) -> tuple[int, int]:
        return self.lab.projector.resolution

    def _do_show(self, image: np.ndarray, counter: int) -> None:
        self.lab.show(image, counter)
