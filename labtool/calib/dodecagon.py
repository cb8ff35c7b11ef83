"""From images to a dodecagon calibration: detect in each image, audit the views, calibrate.

This is the shared workflow behind ``labtool calibrate dodecagon`` and the recipe's solve step.
It is pure apart from the ``images`` it is handed (already decoded arrays).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..detect.polygon import PolygonDetection, PolygonDetectorConfig, detect_polygon
from ..errors import DegenerateInputError, InputError
from .polygon import CalibrationResult, calibrate_polygon, min_views
from .refine import RefineOptions
from .views import PolygonView, ViewReport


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
        s = (int(img.shape[1]), int(img.shape[0]))
        if size is None:
            size = s
        elif s != size:
            raise InputError(
                f"{name}: image size {s[0]}x{s[1]} differs from {size[0]}x{size[1]} of the others",
                advice="calibrate one camera (one image size) at a time",
            )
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
    views = [PolygonView(n, d.vertices, d.edge_points) for n, d in zip(names, dets, strict=True) if d.ok]
    need = min_views(zero_skew=options.fix_skew, square_pixels=False)
    rejected = [ViewReport(n, False, d.reason) for n, d in zip(names, dets, strict=True) if not d.ok]
    if len(views) < need:
        detail = "; ".join(f"{r.name}: {r.reason}" for r in rejected[:3])
        raise DegenerateInputError(
            f"{len(views)} of {len(names)} images show the whole dodecagon, need at least {need}"
            + (f" ({detail}{'; ...' if len(rejected) > 3 else ''})" if detail else ""),
            advice="capture more views of the whole pattern, tilted 20-60 degrees about different axes",
        )

    def ref_progress(it: int, rms: float) -> None:
        if progress is not None:
            progress(f"refining: iteration {it}, RMS {rms:.4f} px", min(0.99, 0.5 + 0.02 * it))

    result = calibrate_polygon(
        views, size, circumradius_mm=circumradius_mm, options=options, refine=refine, progress=ref_progress
    )
    # Re-insert the rejected views so the audit follows the input order.
    by_name = {r.name: r for r in result.views}
    pose_by = dict(zip([v.name for v in views], [result.poses[i] for i in range(len(views))], strict=True))
    res_by = dict(zip([v.name for v in views], [result.residuals[i] for i in range(len(views))], strict=True))
    rej_by = {r.name: r for r in rejected}
    result.views = [by_name.get(n) or rej_by[n] for n in names]
    result.poses = [pose_by.get(n) for n in names]
    result.residuals = [res_by.get(n) for n in names]
    return result
