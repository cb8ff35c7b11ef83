"""Shared fixtures: rendered views from the simulated lab (expensive, so session-scoped)."""

from __future__ import annotations

import os

# Numerical work here is many small decompositions: BLAS threads only oversubscribe the cores
# (a 4800x68 SVD ran 12x slower with them on a loaded 2-core machine). Set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest
from labtest_support import ACCEPTANCE_NOISE

from labtool.sim.datasets import ViewSet, default_camera, dodecagon_views
from labtool.sim.render import RenderSettings

# The acceptance set of the dodecagon issue: 1280x960, f about 1100 px, 10 views tilted 20-60
# degrees, blur 0.7 px, noise 2 grey levels, k1 = -0.1, cluttered background.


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
