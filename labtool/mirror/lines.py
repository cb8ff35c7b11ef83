"""The printed straight lines on the board around the mirror, with sub-pixel centre points.

In the black frame the lines are dark stripes on the bright board. Pipeline: dark pixels outside
the mirror (its outer rim dilated) -> connected components that are long, thin and straight ->
per component, intensity profiles across the stripe every 2 px along it -> the centroid of the
darkness on each profile (the stripe centre; unbiased under any symmetric blur) -> a total
least-squares line through the undistorted centres, outliers removed. Collinear pieces (a line
interrupted by the mirror) are merged. Raw image pixels throughout; the fitted lines are in
undistorted pixels (``a^2 + b^2 = 1``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..detect.subpixel import sample_bilinear
from ..geometry.conics import sampson_distance
from ..geometry.lines import fit_line
from ..models.camera import CameraModel
from .errors import LinesNotFound
from .rims import RimDetection


@dataclass
class BoardLine:
    """A printed line: ``points`` (M, 2) raw px on its centre, ``line`` (3,) undistorted TLS line,
    ``length_px`` the extent of the points, ``rms_px`` their distance to the line and
    ``undistorted`` (M, 2) the points in undistorted px."""

    points: np.ndarray
    line: np.ndarray
    length_px: float
    rms_px: float
    undistorted: np.ndarray


def _undistort(camera: CameraModel | None, p: np.ndarray) -> np.ndarray:
    return camera.undistort_pixels(p) if camera is not None and np.any(camera.dist) else p


def _centres(grey: np.ndarray, p0: np.ndarray, u: np.ndarray, length: float, width: float) -> np.ndarray:
    """Stripe centre points (K, 2) from profiles across the stripe through ``p0 + s u``."""
    nrm = np.array([-u[1], u[0]])
    s = np.arange(4.0, length - 4.0, 2.0)
    if s.size == 0:
        return np.zeros((0, 2))
    half = 0.5 * width + 3.0
    t = np.arange(-half - 4.0, half + 4.0 + 1e-9, 0.25)
    P = p0 + s[:, None] * u
    Q = P[:, None, :] + t[None, :, None] * nrm
    prof = sample_bilinear(grey, Q[..., 0], Q[..., 1])
    outer = np.abs(t) > half
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        bright = np.nanmedian(np.where(outer, prof, np.nan), axis=1)
        dark = np.nanmin(prof, axis=1)
    wt = np.where(np.abs(t) <= half, np.clip(bright[:, None] - prof, 0.0, None), 0.0)
    tot = wt.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN profiles beyond the image border
        c = (wt * t).sum(axis=1) / tot
        # both sides bright: the board around a printed stripe (not an edge of the board)
        side = np.c_[
            np.nanmedian(np.where(t < -half, prof, np.nan), axis=1),
            np.nanmedian(np.where(t > half, prof, np.nan), axis=1),
        ]
    ok = np.isfinite(c) & np.all(np.isfinite(prof), axis=1) & (bright - dark > 20.0)
    ok &= np.abs(side[:, 0] - side[:, 1]) < 0.3 * (bright - dark)
    return (P + c[:, None] * nrm)[ok]


def detect_lines(
    image: np.ndarray,
    rims: RimDetection,
    camera: CameraModel | None = None,
    *,
    min_length_px: float = 100.0,
    rim_clearance_px: float = 6.0,
    max_width_px: float = 12.0,
) -> list[BoardLine]:
    """The straight printed lines outside the mirror in the black frame ``image`` (H, W).

    Lines up to ``max_width_px`` wide in the image are found.

    Returns the lines, longest first; raises :class:`LinesNotFound` if fewer than two are at
    least ``min_length_px`` long.
    """
    import cv2

    from ..detect.polygon import to_grey

    grey = to_grey(image)
    h, w = grey.shape
    lo, hi = np.percentile(grey, [1, 99])
    # thin dark structures: darker than their closing (black-hat) by a fifth of the image contrast;
    # a global threshold would lose thin, blurred or foreshortened lines
    k = int(2 * np.ceil(max_width_px) + 1)
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    blackhat = cv2.morphologyEx(grey.astype(np.float32), cv2.MORPH_BLACKHAT, se)
    dark = blackhat > 0.2 * (hi - lo)
    vv, uu = np.mgrid[0:h, 0:w]
    # exclude the mirror: inside the outer rim plus a clearance (a box first, for speed)
    E = rims.outer.E
    pts = rims.outer.points
    lo = np.floor(pts.min(0) - 3 * rim_clearance_px).astype(int)
    hi = np.ceil(pts.max(0) + 3 * rim_clearance_px).astype(int)
    r0, r1, c0, c1 = max(lo[1], 0), min(hi[1], h), max(lo[0], 0), min(hi[0], w)
    sub = np.c_[uu[r0:r1, c0:c1].ravel(), vv[r0:r1, c0:c1].ravel()].astype(float)
    inside = (sampson_distance(E, sub) < rim_clearance_px).reshape(r1 - r0, c1 - c0)
    dark[r0:r1, c0:c1] &= ~inside
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dark.astype(np.uint8), connectivity=8)
    found: list[tuple[np.ndarray, np.ndarray, float, float]] = []
    for k in range(1, n):
        bw, bh, area = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT], stats[k, cv2.CC_STAT_AREA]
        if max(bw, bh) < 0.5 * min_length_px or area < 20:
            continue
        ys, xs = np.nonzero(lab == k)
        P = np.c_[xs, ys].astype(float)
        m = P.mean(0)
        ev, evec = np.linalg.eigh(np.cov((P - m).T))  # ascending; a 2x2 problem, no tall SVD
        u = evec[:, 1]
        proj = (P - m) @ u
        length = float(proj.max() - proj.min())
        width = 4.0 * float(np.sqrt(max(ev[0], 0.0)))
        if length < 0.5 * min_length_px or width > 0.15 * length or width > 2 * max_width_px:
            continue
        c = _centres(grey, m + proj.min() * u, u, length, max(width, 2.0))
        if len(c) < 10:
            continue
        found.append((c, u, length, width))
    lines = _merge([_fit(c, camera) for c, *_ in found if len(c) >= 10])
    lines = [ln for ln in lines if ln is not None and ln.length_px >= min_length_px]
    lines.sort(key=lambda ln: -ln.length_px)
    if len(lines) < 2:
        raise LinesNotFound(
            f"found {len(lines)} printed line(s) of at least {min_length_px:.0f} px beside the mirror, "
            "need 2",
            advice="print two orthogonal dark lines (a cross or an L) on the board next to the mirror, "
            "in view",
        )
    return lines


def _fit(points: np.ndarray, camera: CameraModel | None) -> BoardLine | None:
    """TLS line through the undistorted ``points`` with 3-MAD outlier rejection."""
    keep = np.ones(len(points), bool)
    und = _undistort(camera, points)
    for _ in range(3):
        if keep.sum() < 10:
            return None
        ln = fit_line(und[keep])
        r = und @ ln[:2] + ln[2]
        mad = 1.4826 * np.median(np.abs(r[keep]))
        keep = np.abs(r) <= max(0.3, 3.0 * mad)
    return _line(points[keep], und[keep])


def _line(points: np.ndarray, und: np.ndarray) -> BoardLine:
    ln = fit_line(und)
    ext = float(np.ptp((und - und.mean(0)) @ np.array([-ln[1], ln[0]])))
    r = und @ ln[:2] + ln[2]
    return BoardLine(points, ln, ext, float(np.sqrt(np.mean(r**2))), und)


def _merge(lines: list[BoardLine | None]) -> list[BoardLine]:
    """Merge pieces of one printed line (the same image line within 1 degree and 2 px)."""
    out: list[BoardLine] = [ln for ln in lines if ln is not None]
    i = 0
    while i < len(out):
        for j in range(i + 1, len(out)):
            a, b = out[i], out[j]
            cross = abs(a.line[0] * b.line[1] - a.line[1] * b.line[0])
            mid = np.median(b.undistorted, axis=0)
            if cross < np.sin(np.radians(1.0)) and abs(mid @ a.line[:2] + a.line[2]) < 2.0:
                out[i] = _line(np.r_[a.points, b.points], np.r_[a.undistorted, b.undistorted])
                out.pop(j)
                break
        else:
            i += 1
    return out
