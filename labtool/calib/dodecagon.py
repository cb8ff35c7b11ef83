"""From images to a dodecagon calibration: detect in each image, audit the views, calibrate.

This is the shared workflow behind ``labtool calibrate dodecagon`` and the recipe's solve step.
It is pure apart from the ``images`` it is handed (already decoded arrays).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..detect.polygon import PolygonDetection, PolygonDetectorConfig, detect_polygon
from ..errors import InputError
from .polygon import CalibrationResult, calibrate_polygon, min_views
from .refine import RefineOptions
from .views import (
    PolygonView,
    ViewReport,
    image_size_of,
    refinement_progress,
    require_views,
    restore_input_order,
)

# Median residual edge asymmetry (px) above which the camera's response is reported as not
# modelled (power-law responses leave < 0.01 px; a filmic S-curve about 0.1 px).
ASYMMETRY_WARNING_PX = 0.03


def detect_views(
    images: Sequence[np.ndarray],
    names: Sequence[str],
    config: PolygonDetectorConfig = PolygonDetectorConfig(),
    progress: Callable[[int, int, str], None] | None = None,
) -> tuple[list[PolygonDetection], tuple[int, int]]:
    """Detect the polygon in every image; returns the detections and the common image size.

    Raises :class:`InputError` if the images differ in size.
    """
    size = None
    dets = []
    for i, (img, name) in enumerate(zip(images, names, strict=True)):
        size = image_size_of(img, name, size)
        dets.append(detect_polygon(img, config))
        if progress is not None:
            progress(i + 1, len(images), name)
    if size is None:
        raise InputError("no images given")
    return dets, size


def calibrate_dodecagon_images(
    images: Sequence[np.ndarray],
    names: Sequence[str],
    *,
    circumradius_mm: float = 80.0,
    options: RefineOptions = RefineOptions(),
    refine: bool = True,
    progress: Callable[[str, float], None] | None = None,
) -> CalibrationResult:
    """Detect the dodecagon in ``images`` and calibrate the camera.

    Views where the pattern is not found are kept in the report with the detector's reason.
    Raises :class:`DegenerateInputError` with the per-view reasons when too few views are usable.
    """

    def det_progress(i: int, n: int, name: str) -> None:
        if progress is not None:
            progress(f"detected {i}/{n}: {name}", 0.5 * i / n)

    dets, size = detect_views(images, names, progress=det_progress)
    views = [
        PolygonView(n, d.vertices, d.edge_points, d.edge_sigma)
        for n, d in zip(names, dets, strict=True)
        if d.ok
    ]
    need = min_views(zero_skew=options.fix_skew, square_pixels=False)
    rejected = [ViewReport(n, False, d.reason) for n, d in zip(names, dets, strict=True) if not d.ok]
    require_views(len(views), names, rejected, need, "dodecagon")
    ref_progress = refinement_progress(progress)

    result = calibrate_polygon(
        views, size, circumradius_mm=circumradius_mm, options=options, refine=refine, progress=ref_progress
    )
    asym = [d.edge_asymmetry_px for d in dets if d.ok and np.isfinite(d.edge_asymmetry_px)]
    if asym and abs(float(np.median(asym))) > ASYMMETRY_WARNING_PX:
        result.warnings.append(
            f"the pattern's edges stay asymmetric after linearising the image ({np.median(asym):+.3f} px "
            "at the 10/90 % levels): the camera applies a tone curve that is not a power law (an S-curve, "
            "contrast or sharpening); the calibration may be biased beyond its standard deviations - "
            "switch the camera to a linear or plain gamma output"
        )
    return restore_input_order(result, names, [v.name for v in views], rejected)
