"""Shared fixtures: rendered views from the simulated lab (expensive, so session-scoped)."""

from __future__ import annotations

import numpy as np
import pytest

from labtool.sim.datasets import ViewSet, default_camera, dodecagon_views
from labtool.sim.render import RenderSettings

# The acceptance set of the dodecagon issue: 1280x960, f about 1100 px, 10 views tilted 20-60
# degrees, blur 0.7 px, noise 2 grey levels, k1 = -0.1, cluttered background.
ACCEPTANCE_NOISE = (2.0, 0.5, 4.0)


@pytest.fixture(scope="session")
def acceptance_views() -> ViewSet:
    """10 dodecagon views exposed at noise 2 (``exposures[0]``), 0.5 and 4 grey levels."""
    settings = [RenderSettings(blur_px=0.7, noise_grey=n) for n in ACCEPTANCE_NOISE]
    return dodecagon_views(10, seed=2, camera=default_camera(k1=-0.1), settings=settings, clutter=True)


@pytest.fixture(scope="session")
def undistorted_views() -> ViewSet:
    """The same protocol without lens distortion (for the book's linear solution)."""
    return dodecagon_views(
        10,
        seed=3,
        camera=default_camera(k1=0.0),
        settings=RenderSettings(blur_px=0.7, noise_grey=2.0),
        clutter=True,
    )


def match_cyclic(truth: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Per-vertex distances (n,) after the best cyclic shift of ``truth`` onto ``found``."""
    n = len(truth)
    errs = [np.linalg.norm(np.roll(truth, -k, axis=0) - found, axis=1) for k in range(n)]
    return min(errs, key=lambda e: e.sum())
