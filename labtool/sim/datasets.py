"""Ready-made simulated data sets (the ground truth behind tests, benchmarks and demos)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.camera import CameraModel
from ..patterns.dodecagon import dodecagon_layout
from ..patterns.layout import Layout
from .render import Frame, RenderSettings, render_exposures
from .views import ViewSampling, random_target_pose, target_scene


def default_camera(k1: float = -0.1, size: tuple[int, int] = (1280, 960), f: float = 1100.0) -> CameraModel:
    """The simulated lab's standard camera: ``f`` px, principal point near the centre, ``k1``."""
    w, h = size
    K = np.array([[f, 0.0, w / 2 + 3.7], [0.0, f * 1.002, h / 2 - 2.3], [0.0, 0.0, 1.0]])
    return CameraModel(K, [k1, 0.0, 0.0, 0.0, 0.0], size)


@dataclass
class ViewSet:
    """Rendered views of one layout with their ground truth; ``exposures[j]`` holds the same
    views under ``settings[j]`` (``frames`` is ``exposures[0]``)."""

    layout: Layout
    camera: CameraModel
    exposures: list[list[Frame]]

    @property
    def frames(self) -> list[Frame]:
        return self.exposures[0]


def target_views(
    layout: Layout,
    n_views: int,
    seed: int,
    *,
    camera: CameraModel | None = None,
    settings: RenderSettings | list[RenderSettings] = RenderSettings(),
    sampling: ViewSampling = ViewSampling(),
    clutter: bool = True,
    feature: str = "vertices",
    radius_mm: float | None = None,
) -> ViewSet:
    """Render ``n_views`` random views of ``layout`` (camera at the origin, target moved).

    Poses, clutter and noise all derive from ``seed``. Every feature named ``feature`` stays
    inside the image. A list of ``settings`` renders each pose once and exposes it under each.
    """
    camera = camera or default_camera()
    settings_list = settings if isinstance(settings, list) else [settings]
    rng = np.random.default_rng(seed)
    pts = layout.features[feature]
    radius = radius_mm or float(np.max(np.linalg.norm(pts, axis=1)))
    exposures: list[list[Frame]] = [[] for _ in settings_list]
    for i in range(n_views):
        R, t = random_target_pose(rng, camera, pts, radius, sampling)
        scene = target_scene(layout, R, t, clutter_seed=seed * 1000 + i if clutter else None)
        for j, f in enumerate(render_exposures(scene, camera, np.eye(3), np.zeros(3), settings_list, rng)):
            exposures[j].append(f)
    return ViewSet(layout, camera, exposures)


def dodecagon_views(n_views: int = 10, seed: int = 0, *, circumradius_mm: float = 80.0, **kwargs) -> ViewSet:
    """:func:`target_views` of the printed dodecagon (A4, ``circumradius_mm``)."""
    return target_views(dodecagon_layout(circumradius_mm), n_views, seed, **kwargs)
