"""The simulated lab: a numpy ray caster over textured planes, lights and (later) mirrors.

Every rendered :class:`Frame` carries its :class:`FrameTruth`. Tests, benchmarks, the demo and
the ``sim`` device backends all render through this package.

    >>> from labtool.sim import render, target_scene            # doctest: +SKIP
"""

from .render import Frame, FrameTruth, RenderSettings, camera_rays, render, render_exposures, render_radiance
from .scene import (
    Disc,
    FlatPolygon,
    PlanarObject,
    PrintedSheet,
    Projector,
    Scene,
    TexturedWall,
    clutter_texture,
    layout_reflectance,
)
from .views import ViewSampling, random_target_pose, target_scene

__all__ = [
    "Disc",
    "FlatPolygon",
    "Frame",
    "FrameTruth",
    "PlanarObject",
    "PrintedSheet",
    "Projector",
    "RenderSettings",
    "Scene",
    "TexturedWall",
    "ViewSampling",
    "camera_rays",
    "clutter_texture",
    "layout_reflectance",
    "random_target_pose",
    "render",
    "render_exposures",
    "render_radiance",
    "target_scene",
]
