"""An independent image-formation pipeline for testing detectors against biases.

Unlike :mod:`labtool.sim.render` (an analytic ray caster with exact ink coverage), this package
prints the layout into a reflectance texture (SDF rasterisation with ink spread, paper texture
and toner variation), lays it on a desk with decoys, shading and an optional occluder, and
forms each view by inverse warping (undistorted sub-sample rays, plane intersection, bilinear
``cv2.remap`` look-ups), a PSF on the supersampled grid, pixel-area averaging, vignetting,
shot and read noise, a response curve, quantisation and an optional JPEG round trip.

    >>> from labtool.sim.imaging import render_views                      # doctest: +SKIP
    >>> frames = render_views(dodecagon_layout(80.0), camera, 8, seed=1, conditions="webcam")
"""

from .conditions import CONDITIONS, ImagingConditions
from .optics import (
    PSF,
    apply_psf,
    defocus_kernel,
    gaussian_kernel,
    kernel_moments,
    lens_kernel,
    motion_kernel,
)
from .printing import (
    Capsule,
    PrintedSheet,
    PrintSettings,
    TextureGrid,
    fractal_noise,
    print_layout,
    rasterise,
)
from .scene import DeskScene, SceneSettings, build_scene, ink_bbox
from .sensor import SensorSettings, expose, gamma_oetf, quantise, response, scurve_oetf, srgb_oetf
from .views import ImagingFrame, draw_pose, make_scene, project_features, render_view, render_views
from .warp import ray_grid, render_image, render_reflectance, roundtrip_error_px

__all__ = [
    "CONDITIONS",
    "PSF",
    "Capsule",
    "DeskScene",
    "ImagingConditions",
    "ImagingFrame",
    "PrintSettings",
    "PrintedSheet",
    "SceneSettings",
    "SensorSettings",
    "TextureGrid",
    "apply_psf",
    "build_scene",
    "defocus_kernel",
    "draw_pose",
    "expose",
    "fractal_noise",
    "gamma_oetf",
    "gaussian_kernel",
    "ink_bbox",
    "kernel_moments",
    "lens_kernel",
    "make_scene",
    "motion_kernel",
    "print_layout",
    "project_features",
    "quantise",
    "rasterise",
    "ray_grid",
    "render_image",
    "render_reflectance",
    "render_view",
    "render_views",
    "response",
    "roundtrip_error_px",
    "scurve_oetf",
    "srgb_oetf",
]
