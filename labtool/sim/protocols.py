"""Pose protocols of the specs, shared by tests and benchmarks (no rendering involved)."""

from __future__ import annotations

import numpy as np

from ..geometry.rotations import look_at


def spec_protocol_pose(
    rng: np.random.Generator,
    tilt_deg: tuple[float, float] | float = (20.0, 60.0),
    distance: tuple[float, float] = (8.0, 12.0),
    target_half_width: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A random view of the plane ``Z = 0`` by the static-calibration spec's protocol (0.7).

    Tilt ``theta ~ U[tilt_deg]`` (a single number: that tilt, drawing nothing), azimuth
    ``phi ~ U[0, 2 pi)``, distance ``d ~ U[distance]`` (the pattern's own length unit); camera
    centre ``C = d (sin theta cos phi, sin theta sin phi, cos theta)`` looking at ``(tx, ty, 0)``
    with ``tx, ty ~ U[-w, w]``, then a roll ``psi ~ U[0, 2 pi)`` about the optical axis. Returns
    the world-to-camera pose ``(R, t)``, ``x = R X + t``.
    """
    th = np.radians(tilt_deg if np.isscalar(tilt_deg) else rng.uniform(*tilt_deg))
    ph = rng.uniform(0, 2 * np.pi)
    C = rng.uniform(*distance) * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    T = np.array(
        [
            rng.uniform(-target_half_width, target_half_width),
            rng.uniform(-target_half_width, target_half_width),
            0.0,
        ]
    )
    return look_at(C, T, roll=rng.uniform(0, 2 * np.pi))
