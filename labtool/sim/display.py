"""An emissive flat-panel display for the simulated lab.

Display frame (docs/conventions.md, spec display-mirror-calibration §3): origin at the centre of
the top-left pixel, x along the columns (right), y along the rows (down), z = x cross y *into* the
screen; pixel (m, n), 0-based, sits at ``(m p, n p, 0)`` mm and covers ``p x p`` around it. Its
pose is ``X_world = R_world_display @ X_display + t_world_display``.

As a :class:`~labtool.sim.scene.PlanarObject` the display's object frame must have its front
(the viewing side, ``-z_display``) along ``+z_obj``, so ``R_world_obj = R_world_display @
diag(1, -1, -1)``: ``x_obj = x_display`` and ``y_obj = -y_display``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .scene import PlanarObject

FLIP_YZ = np.diag([1.0, -1.0, -1.0])  # display frame <-> object frame (front +z_obj)


@dataclass
class Display(PlanarObject):
    """An emissive display of ``resolution = (W, H)`` pixels with pitch ``pitch_mm``.

    It shows ``image`` ((H, W), uint8 or float in [0, 1]): each pixel emits
    ``luminance * (black_level + (1 - black_level) * value)`` (nearest pixel, no gamma; radiance
    1.0 = white paper). A ``bezel_mm`` frame around the active area is non-emissive, a dark diffuse
    surface of reflectance ``bezel_reflectance`` lit by the scene. Seen from behind it is not hit.
    """

    resolution: tuple[int, int] = (1366, 768)
    pitch_mm: float = 0.264
    luminance: float = 1.0
    black_level: float = 0.0
    bezel_mm: float = 8.0
    bezel_reflectance: float = 0.04
    image: np.ndarray = field(default_factory=lambda: np.zeros((1, 1), np.float32))

    def __post_init__(self) -> None:
        super().__post_init__()
        self.show(self.image if self.image.shape[:2] == self.shape else np.zeros(self.shape, np.float32))

    @classmethod
    def at_pose(
        cls, name: str, R_world_display: np.ndarray, t_world_display: np.ndarray, **kwargs
    ) -> Display:
        """A display whose *display frame* (see the module doc) has the given pose."""
        R = np.asarray(R_world_display, float) @ FLIP_YZ
        return cls(name, R, np.asarray(t_world_display, float), **kwargs)

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape (H, W)."""
        return (int(self.resolution[1]), int(self.resolution[0]))

    @property
    def R_world_display(self) -> np.ndarray:
        """Rotation (3, 3) of the display frame, ``X_world = R X_display + t``."""
        return self.R_world_obj @ FLIP_YZ

    def show(self, image: np.ndarray) -> None:
        """Show ``image`` (H, W): uint8 (0-255) or float in [0, 1]."""
        img = np.asarray(image)
        if img.shape[:2] != self.shape:
            raise ValueError(f"display image must be {self.shape}, got {img.shape}")
        if img.ndim == 3:
            img = img.mean(axis=2)
        self.image = (img / 255.0 if img.dtype.kind in "ui" else img).astype(np.float32)

    def emission(self, value: np.ndarray) -> np.ndarray:
        """Radiance of pixels showing ``value`` in [0, 1] (any shape)."""
        return self.luminance * (self.black_level + (1.0 - self.black_level) * np.asarray(value))

    def pixel_indices(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nearest pixel ``(m, n)`` (N,) int of object-frame points ``xy`` (N, 2) mm, and whether
        each point lies on the active area (N,) bool."""
        p = self.pitch_mm
        mf = xy[:, 0] / p
        nf = -xy[:, 1] / p
        w, h = self.resolution
        active = (mf >= -0.5) & (mf < w - 0.5) & (nf >= -0.5) & (nf < h - 0.5)
        m = np.clip(np.floor(mf + 0.5).astype(np.int64), 0, w - 1)
        n = np.clip(np.floor(nf + 0.5).astype(np.int64), 0, h - 1)
        return m, n, active

    def contains(self, xy: np.ndarray) -> np.ndarray:
        p, b = self.pitch_mm, self.bezel_mm
        w, h = self.resolution
        x, y = xy[:, 0], -xy[:, 1]
        return (x >= -0.5 * p - b) & (x <= (w - 0.5) * p + b) & (y >= -0.5 * p - b) & (y <= (h - 0.5) * p + b)

    def radiance(self, tracer, o, d, s, xy, depth):
        m, n, active = self.pixel_indices(xy)
        out = np.empty(len(xy), np.float32)
        out[active] = self.emission(self.image[n[active], m[active]])
        if (~active).any():
            E = tracer.scene.irradiance(o, d, s, self.normal_world())
            E = E[~active] if np.ndim(E) else E
            out[~active] = self.bezel_reflectance * E
        return out
