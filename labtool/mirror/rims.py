"""Both rim ellipses of the annular mirror in the black frame, with sub-pixel edge points.

With the display black, the annulus shows dark reflections while the board around the mirror
and in its hole is bright (spec §5.2). Pipeline: dark regions at a mid-grey threshold -> a dark
region with an elliptical outline and an elliptical hole -> per rim, intensity profiles along
the ellipse normals at about one per pixel of perimeter -> the mid-level crossing on each
profile (:func:`labtool.detect.subpixel.edge_crossings`) -> robust conic fit. A rim whose edge
is missing over an arc (occluded, cut by the border) raises :class:`RimOccluded`.

Edges in linear light. The mid-level crossing lies on a blurred edge only when the image is
linear in the light: a compressive camera response (sRGB, gamma 2.2, most webcams and JPEGs)
moves it towards the dark side by a fraction of the blur width, here towards the black mirror on
both rims (the outer rim shrinks, the inner one grows: about 0.6 px at 0.7 px blur; on the
simulated lab at 1280x960 under sRGB that put the mirror 0.6-1.7 mm too far away and the display
2-4.5 mm off). Given the camera's response
exponent (``response_gamma``, estimated from the Gray-code frames by
:func:`labtool.mirror.response.estimate_response_from_frames`), the rims are located once in the
grey levels as they are and then again, from there, in the linearised image
``255 (grey / 255) ** gamma``, where a symmetric blur leaves the mid-level on the edge.

Pixel coordinates: raw image pixels (pixel centres at integers). Conics fitted to the edge
points are given both in raw pixels (for masks) and undistorted (for the geometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..detect.polygon import to_grey
from ..detect.subpixel import edge_crossings
from ..geometry.conics import ellipse_parameters, is_ellipse, sample_ellipse, sampson_distance
from ..models.camera import CameraModel
from .errors import MirrorNotFound, RimOccluded
from .plane import fit_rim_conic
from .response import linearise


@dataclass
class Rim:
    """One rim: ``points`` (M, 2) raw px sub-pixel edge points (inliers), ``E`` (3, 3) their conic
    in raw px, ``E_undistorted`` in undistorted px, ``coverage`` the fraction of the perimeter
    with an edge point, ``max_gap_deg`` the largest angular gap, ``rms_px`` the fit residual."""

    points: np.ndarray
    E: np.ndarray
    E_undistorted: np.ndarray
    coverage: float
    max_gap_deg: float
    rms_px: float


@dataclass
class RimDetection:
    """The outer and inner rims and the grey level used to separate mirror and board.

    response_gamma: the exponent that linearised the image (``255 (grey / 255) ** gamma`` on the
    0-255 scale of :func:`~labtool.detect.polygon.to_grey`) before the rims were located; 1.0: as
    is.
    """

    outer: Rim
    inner: Rim
    level: float
    response_gamma: float = 1.0


# Least mirror-board step of a rim profile, as a fraction of the image's range (1st to 99th
# percentile): relative, so any bit depth and the linearised image behave alike (about 15 grey
# levels on the simulated lab's 8-bit frames).
PROFILE_CONTRAST = 0.07


def _contour_ellipse(pts: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Robust conic of contour points (N, 2): refit without points more than 3 px off; returns
    ``(E, inlier fraction)`` or None."""
    if len(pts) < 20:
        return None
    keep = np.ones(len(pts), bool)
    E = None
    for _ in range(4):
        if keep.sum() < 20:
            return None
        E = fit_rim_conic(pts[keep])
        if not is_ellipse(E):
            return None
        r = np.abs(sampson_distance(E, pts))
        keep = r < 3.0
    return E, float(keep.mean())


def _undistort(camera: CameraModel | None, p: np.ndarray) -> np.ndarray:
    return camera.undistort_pixels(p) if camera is not None and np.any(camera.dist) else p


def _subpixel_rim(
    grey: np.ndarray,
    E: np.ndarray,
    inward_bright: bool,
    camera: CameraModel | None,
    name: str,
    min_contrast: float,
) -> Rim:
    """Sub-pixel edge points of the rim near the coarse conic ``E`` (raw px); ``inward_bright``:
    the bright side is towards the ellipse's centre (the inner rim); ``min_contrast``: least
    profile step in ``grey``'s units."""
    h, w = grey.shape
    centre, _, b, _ = ellipse_parameters(E)
    pts0 = sample_ellipse(E, np.linspace(0, 2 * np.pi, 720, endpoint=False))
    perim = float(np.sum(np.linalg.norm(np.roll(pts0, -1, 0) - pts0, axis=1)))
    m = max(round(perim), 60)
    th = np.linspace(0, 2 * np.pi, m, endpoint=False)
    half = float(np.clip(0.25 * b, 2.5, 6.0))
    ok_all = np.zeros(m, bool)
    pts = sample_ellipse(E, th)
    for _ in range(2):
        hom = np.c_[pts, np.ones(m)] @ E
        nrm = hom[:, :2] / np.linalg.norm(hom[:, :2], axis=1, keepdims=True)
        out = np.sign(np.sum((pts - centre) * nrm, axis=1))[:, None] * nrm  # outward normals
        nrm = -out if inward_bright else out
        off, ok = edge_crossings(grey, pts, nrm, half_width=half, step=0.25, min_contrast=min_contrast)
        ok &= np.abs(off) < half - 1.0
        edge = pts + off[:, None] * nrm
        if ok.sum() < 20:
            break
        und = _undistort(camera, edge[ok])
        Eu = fit_rim_conic(und)
        r = sampson_distance(Eu, und)
        mad = 1.4826 * np.median(np.abs(r - np.median(r)))
        good = np.abs(r) <= max(0.5, 4.0 * mad)
        idx = np.flatnonzero(ok)
        ok[idx[~good]] = False
        ok_all = ok
        E = fit_rim_conic(edge[ok])
        pts = sample_ellipse(E, th)
    border = (pts0[:, 0] < 2) | (pts0[:, 1] < 2) | (pts0[:, 0] > w - 3) | (pts0[:, 1] > h - 3)
    if border.any():
        raise RimOccluded(
            f"the {name} mirror rim is cut by the image border",
            advice="move the mirror (or the camera) so that the whole platter is in view",
        )
    coverage = float(ok_all.mean())
    gaps = np.diff(np.r_[np.flatnonzero(ok_all), np.flatnonzero(ok_all)[:1] + m]) if ok_all.any() else [m]
    max_gap = 360.0 * float(np.max(gaps)) / m
    # a thin printed stroke crossing the rim (a diagonal running under the mirror) hides the edge
    # over a few px only (``m`` samples: about one per px of perimeter); an occluder over more
    long_gap = max_gap > 8.0 and float(np.max(gaps)) * perim / m > 14.0
    if coverage < 0.75 or long_gap:
        raise RimOccluded(
            f"the {name} mirror rim is open or occluded: edge found on {100 * coverage:.0f} % of it, "
            f"largest gap {max_gap:.0f} deg",
            advice="clear the view of the whole rim (no hands, cables or reflections across it)",
        )
    edge_ok = edge[ok_all]
    Eu = fit_rim_conic(_undistort(camera, edge_ok))
    rms = float(np.sqrt(np.mean(sampson_distance(Eu, _undistort(camera, edge_ok)) ** 2)))
    return Rim(edge_ok, fit_rim_conic(edge_ok), Eu, coverage, max_gap, rms)


def detect_rims(
    image: np.ndarray,
    camera: CameraModel | None = None,
    *,
    min_radius_px: float = 12.0,
    response_gamma: float = 1.0,
) -> RimDetection:
    """Find the annular mirror's outer and inner rim in the black frame ``image`` (H, W).

    ``response_gamma``: the camera's response exponent (1.0: linear); other values locate the
    edges again in the linearised image (see the module doc). Estimate it from the frame set
    with :func:`labtool.mirror.response.estimate_response_from_frames`; the detector cannot
    estimate it from the black frame alone.

    Raises :class:`MirrorNotFound` when no dark ring with an elliptical hole is found and
    :class:`RimOccluded` when a rim is cut by the border, occluded or partly missing.
    """
    import cv2

    grey = to_grey(image)
    lo, hi = np.percentile(grey, [1, 99])
    if hi - lo < 30:
        raise MirrorNotFound(
            f"no annular mirror in the black frame: it has no contrast (grey {lo:.0f}-{hi:.0f})",
            advice="light the board around the mirror and check the exposure",
        )
    level = lo + 0.5 * (hi - lo)
    mask = (grey < level).astype(np.uint8)
    # thin dark strokes printed on the board (a square's diagonals running under the mirror, a
    # cross) touch the ring and cross its hole; an opening removes them and keeps the ring
    k = 2 * int(np.clip(0.5 * min_radius_px, 2, 6)) + 1
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    contours, hier = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    best = None
    occluded = None
    for k, c in enumerate(contours):
        if hier is None or hier[0, k, 3] != -1 or cv2.contourArea(c) < np.pi * (2 * min_radius_px) ** 2:
            continue
        outer = _contour_ellipse(c[:, 0, :].astype(float))
        holes = [j for j in range(len(contours)) if hier[0, j, 3] == k]
        holes = [j for j in holes if cv2.contourArea(contours[j]) >= np.pi * min_radius_px**2 * 0.25]
        if outer is None or not holes:
            continue
        inner_j = max(holes, key=lambda j: cv2.contourArea(contours[j]))
        inner = _contour_ellipse(contours[inner_j][:, 0, :].astype(float))
        if inner is None:
            continue
        if outer[1] < 0.6 or inner[1] < 0.6:
            occluded = f"the {'outer' if outer[1] < 0.6 else 'inner'} outline of the dark ring is notched"
            continue
        c1, _, b1, _ = ellipse_parameters(outer[0])
        c2, a2, _, _ = ellipse_parameters(inner[0])
        if np.linalg.norm(c1 - c2) > max(0.5 * b1, 3.0) or a2 >= b1:
            continue
        area = cv2.contourArea(c)
        if best is None or area > best[0]:
            best = (area, outer[0], inner[0])
    if best is None:
        if occluded:
            raise RimOccluded(
                f"mirror rim occluded: {occluded}", advice="clear the view of the whole mirror rim"
            )
        raise MirrorNotFound(
            "no annular mirror in the black frame (a dark elliptical ring with a bright hole)",
            advice="put the platter on the bright board in view, the display black, and check the exposure",
        )
    _, E_out, E_in = best
    min_contrast = PROFILE_CONTRAST * float(hi - lo)
    outer = _subpixel_rim(grey, E_out, False, camera, "outer", min_contrast)
    inner = _subpixel_rim(grey, E_in, True, camera, "inner", min_contrast)
    gamma = float(response_gamma)
    if gamma != 1.0:
        lin = linearise(grey, gamma)
        min_contrast = PROFILE_CONTRAST * float(np.ptp(np.percentile(lin, [1, 99])))
        outer = _subpixel_rim(lin, outer.E, False, camera, "outer", min_contrast)
        inner = _subpixel_rim(lin, inner.E, True, camera, "inner", min_contrast)
    return RimDetection(outer, inner, float(level), gamma)


def annulus_mask(rims: RimDetection, shape: tuple[int, int], margin_px: float = 2.0) -> np.ndarray:
    """(H, W) bool: pixels between the rims (raw px) at least ``margin_px`` (Sampson distance)
    inside the outer rim and outside the inner one."""
    h, w = shape
    c, a, _, _ = ellipse_parameters(rims.outer.E)
    r0, r1 = max(int(c[1] - a - 3), 0), min(int(c[1] + a + 4), h)
    c0, c1 = max(int(c[0] - a - 3), 0), min(int(c[0] + a + 4), w)
    mask = np.zeros(shape, bool)
    if r1 <= r0 or c1 <= c0:
        return mask
    vv, uu = np.mgrid[r0:r1, c0:c1]
    p = np.c_[uu.ravel(), vv.ravel()].astype(float)
    d_out = sampson_distance(rims.outer.E, p)
    d_in = sampson_distance(rims.inner.E, p)
    mask[r0:r1, c0:c1] = ((d_out < -margin_px) & (d_in > margin_px)).reshape(r1 - r0, c1 - c0)
    return mask
