"""The ``sim`` camera: renders the simulated lab (:class:`devices.sim_lab.SimLab`) as it is now.

Each grab takes one atomic snapshot of the lab (rig pose and projector image), renders it and
attaches the ground truth: ``metadata["truth"]`` is the :class:`labtool.sim.FrameTruth`,
``metadata["rig_axes"]`` the rig positions (axis units) and ``metadata["projector_frame"]`` the
projector's frame counter at the snapshot. Exposure scales the image linearly (reference 10 ms),
gain in dB; sensor noise is seeded per frame (``seed``, frame index), so runs are repeatable.
Rendering is synchronous, so the grab timeout is not enforced; ``drop_frames``/:meth:`SimCamera.drop_next`
inject timeouts.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from labtool.errors import DeviceTimeout

from .base import Camera
from .sim_lab import SimLab

REFERENCE_EXPOSURE_MS = 10.0


class SimCamera(Camera):
    """A camera that renders ``lab``.

    Parameters
    ----------
    lab: the shared simulated lab.
    exposure_ms, gain_db: initial settings.
    seed: seed of the per-frame noise generators.
    drop_frames: grab numbers (0-based, counting every grab attempt) that time out, to exercise
        callers' error handling.
    """

    #: The noise of frame ``k`` depends only on ``(seed, k)``: a caller that resumes an
    #: interrupted capture may set ``frames_grabbed`` to the next frame's index to reproduce
    #: an uninterrupted run exactly (the recipe engine does; real cameras lack this flag).
    deterministic_noise = True

    def __init__(
        self,
        lab: SimLab,
        *,
        name: str = "sim",
        exposure_ms: float = REFERENCE_EXPOSURE_MS,
        gain_db: float = 0.0,
        seed: int = 0,
        drop_frames: tuple[int, ...] = (),
        timeout_s: float = 5.0,
    ) -> None:
        super().__init__(name, timeout_s=timeout_s)
        self.lab = lab
        self.exposure_ms = float(exposure_ms)
        self.gain = float(gain_db)
        self.seed = seed
        self.drop_frames = set(drop_frames)
        self._attempts = 0

    def drop_next(self, count: int = 1) -> None:
        """Make the next ``count`` grabs time out (fault injection)."""
        self.drop_frames.update(range(self._attempts, self._attempts + count))

    def _do_open(self) -> None:
        pass

    def _do_close(self) -> None:
        pass

    def _do_resolution(self) -> tuple[int, int]:
        return self.lab.camera.image_size

    def _do_grab(self, timeout_s: float) -> tuple[np.ndarray, dict[str, Any]]:
        attempt = self._attempts
        self._attempts += 1
        if attempt in self.drop_frames:
            raise DeviceTimeout(f"camera {self.name}: frame {attempt} dropped (fault injection)")
        state = self.lab.snapshot()
        scale = (self.exposure_ms / REFERENCE_EXPOSURE_MS) * 10.0 ** (self.gain / 20.0)
        rng = np.random.default_rng([self.seed, self.frames_grabbed])
        frame = self.lab.render(state, exposure_scale=scale, rng=rng)
        meta = {
            "truth": frame.truth,
            "rig_axes": state.axes,
            "projector_frame": state.projector_frame,
        }
        return frame.image, meta

    def _do_set_exposure(self, exposure_ms: float) -> None:
        pass  # applied at the next render

    def _do_set_gain(self, gain: float) -> None:
        pass
