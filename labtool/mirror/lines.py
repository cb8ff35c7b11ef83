"""The printed straight lines on the board around the mirror, with sub-pixel centre points.

In the black frame the lines are dark strokes on the bright board: a cross, an L, or a square
with its diagonals, whose strokes may touch or cross. Pipeline:

1. Thin dark structures: darker than the morphological closing of the image (black-hat) by a
   fraction of the local board brightness and of the image's contrast (relative thresholds, so
   8-bit, 12/16-bit and float input behave alike), outside the mirror (its outer rim dilated).
2. Per connected component, straight strokes are split off one at a time: a Hough vote over
   the undistorted pixel positions (a square with its diagonals is one component), the
   strongest line's pixels refined by a total least-squares fit, cut into contiguous runs, and
   removed before the next vote.
3. Per run, intensity profiles across the stroke every pixel along it; each profile's centre is
   the centroid of its darkness below a linear background fitted on both sides, on a window
   re-centred on the estimate until it is symmetric about it. For a stroke profile symmetric
   about its centre (any symmetric blur) the centre does not move under a monotonic camera
   response (gamma, sRGB: the response keeps the profile symmetric) nor under a shading
   gradient (the background's slope is removed). Profiles with a dark side band (a junction,
   a crossing, the mirror, an edge of the board) are dropped.
4. A total least-squares line through the undistorted centres, outliers removed; collinear
   pieces (a line interrupted by the mirror) are merged.

Raw image pixels throughout; the fitted lines are in undistorted pixels (``a^2 + b^2 = 1``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    ``undistorted`` (M, 2) the points in undistorted px; ``width_px`` the stroke's width (the
    darkness-weighted width of its profiles, NaN if not measured)."""

    points: np.ndarray
    line: np.ndarray
    length_px: float
    rms_px: float
    undistorted: np.ndarray
    width_px: float = float("nan")


@dataclass
class _Stats:
    """What the search saw, for a true rejection reason."""

    components: int = 0
    runs: list[float] = field(default_factory=list)  # lengths of straight runs (px)
    profiled: list[float] = field(default_factory=list)  # lengths with enough clean profiles


def _undistort(camera: CameraModel | None, p: np.ndarray) -> np.ndarray:
    return camera.undistort_pixels(p) if camera is not None and np.any(camera.dist) else p


def _distort(camera: CameraModel | None, p: np.ndarray) -> np.ndarray:
    """Undistorted px (..., 2) to raw px."""
    if camera is None or not np.any(camera.dist):
        return p
    from ..models.camera import distort_normalised

    xy = np.linalg.solve(camera.K, np.c_[p.reshape(-1, 2), np.ones(p.size // 2)].T).T[:, :2]
    return camera.normalised_to_pixels(distort_normalised(xy, camera.dist)).reshape(p.shape)


def _hough_peak(P: np.ndarray, width: float) -> tuple[float, float, float]:
    """The strongest line ``x cos(th) + y sin(th) = rho`` through the points (N, 2):
    ``(theta, rho, votes)``, votes summed over a band of ``width`` px."""
    th = np.radians(np.arange(0.0, 180.0, 0.5))
    c, s = np.cos(th), np.sin(th)
    m = P.mean(0)
    Q = P - m
    rmax = float(np.max(np.linalg.norm(Q, axis=1))) + 2.0
    nb = int(2 * np.ceil(rmax)) + 1
    best = (0.0, 0.0, -1.0)
    band = max(round(width), 1)
    kern = np.ones(band)
    for i0 in range(0, len(th), 60):
        rho = Q[:, None, 0] * c[None, i0 : i0 + 60] + Q[:, None, 1] * s[None, i0 : i0 + 60]
        b = np.clip(np.rint(rho + rmax).astype(np.intp), 0, nb - 1)
        nt = b.shape[1]
        acc = np.bincount((b + nb * np.arange(nt)[None, :]).ravel(), minlength=nb * nt).reshape(nt, nb)
        acc = np.apply_along_axis(lambda a: np.convolve(a, kern, "same"), 1, acc.astype(float))
        j, r = np.unravel_index(int(np.argmax(acc)), acc.shape)
        if acc[j, r] > best[2]:
            theta = th[i0 + j]
            best = (float(theta), float(r - rmax + m @ [np.cos(theta), np.sin(theta)]), float(acc[j, r]))
    return best


def _straight_runs(
    U: np.ndarray, width: float, min_piece: float, max_lines: int = 16
) -> list[tuple[np.ndarray, np.ndarray, float, float]]:
    """Split the undistorted pixel positions ``U`` (N, 2) of one component into straight runs:
    ``(point on the line, unit direction, s0, s1)`` with the run between ``s0`` and ``s1``."""
    out = []
    alive = np.ones(len(U), bool)
    tol = 0.5 * width + 1.5
    for _ in range(max_lines):
        P = U[alive]
        if len(P) < min_piece:
            break
        theta, rho, votes = _hough_peak(P, width)
        if votes < 0.5 * min_piece * max(width, 1.0):
            break
        nrm = np.array([np.cos(theta), np.sin(theta)])
        inl = np.abs(P @ nrm - rho) < tol
        for _ in range(2):  # TLS refinement of the band's pixels
            if inl.sum() < 3:
                break
            ln = fit_line(P[inl])
            inl = np.abs(P @ ln[:2] + ln[2]) < tol
        if inl.sum() < 3:
            break
        ln = fit_line(P[inl])
        nrm = ln[:2]
        u = np.array([-nrm[1], nrm[0]])
        p0 = -ln[2] * nrm
        s = (P[inl] - p0) @ u
        order = np.argsort(s)
        ss = s[order]
        cuts = np.flatnonzero(np.diff(ss) > max(4.0, 1.5 * width))
        starts = np.r_[0, cuts + 1]
        ends = np.r_[cuts, len(ss) - 1]
        idx_alive = np.flatnonzero(alive)
        band = np.abs(P @ nrm - (-ln[2])) < tol + 1.0
        kept = False
        for a, b in zip(starts, ends, strict=True):
            s0, s1 = ss[a], ss[b]
            if s1 - s0 >= min_piece:
                out.append((p0, u, float(s0), float(s1)))
                kept = True
            # remove the run's band pixels (kept or not) so the next vote sees other strokes
            sp = (P - p0) @ u
            alive[idx_alive[band & (sp >= s0 - 1.0) & (sp <= s1 + 1.0)]] = False
        if not kept and votes < min_piece * max(width, 1.0):
            break
    return out


def _profile_centres(
    grey: np.ndarray,
    camera: CameraModel | None,
    p0: np.ndarray,
    u: np.ndarray,
    s0: float,
    s1: float,
    width: float,
    min_contrast: float,
    noise: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Stroke centres (K, 2) raw px and their widths (K,) along the undistorted run
    ``p0 + s u``, ``s0 <= s <= s1`` (ends trimmed), from profiles across it in the raw image."""
    trim = width + 3.0
    s = np.arange(s0 + trim, s1 - trim + 1e-9, 1.0)
    if s.size < 5:
        return np.zeros((0, 2)), np.zeros(0)
    Pu = p0 + s[:, None] * u
    P = _distort(camera, Pu)
    Pn = _distort(camera, Pu + 0.5 * u)
    d = Pn - P
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    nrm = np.c_[-d[:, 1], d[:, 0]]
    core = 0.5 * width + 2.5  # stroke plus blur
    side = 3.0  # side bands beyond the core
    step = 0.25
    c = np.zeros(len(s))
    ok = np.ones(len(s), bool)
    depth = np.zeros(len(s))
    wid = np.zeros(len(s))
    tc = np.arange(-core, core + 1e-9, step)
    tsd = np.r_[np.arange(-core - side, -core + 1e-9, step), np.arange(core, core + side + 1e-9, step)]
    for it in range(4):
        Q = P[:, None, :] + (c[:, None] + tc[None, :])[..., None] * nrm[:, None, :]
        prof = sample_bilinear(grey, Q[..., 0], Q[..., 1])
        Qs = P[:, None, :] + (c[:, None] + tsd[None, :])[..., None] * nrm[:, None, :]
        sb = sample_bilinear(grey, Qs[..., 0], Qs[..., 1])
        # linear background a + b t on both side bands
        A = np.c_[np.ones(len(tsd)), tsd]
        coef = np.linalg.lstsq(A, np.nan_to_num(sb).T, rcond=None)[0]  # (2, K)
        bg_c = coef[0][:, None] + coef[1][:, None] * tc[None, :]
        bg_s = coef[0][:, None] + coef[1][:, None] * tsd[None, :]
        wt = np.clip(bg_c - prof, 0.0, None)
        tot = wt.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            dc = (wt * tc).sum(axis=1) / tot
        depth = coef[0] - np.nanmin(prof, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            wid = tot * step / depth
        resid = np.abs(sb - bg_s)
        ok = (
            np.all(np.isfinite(prof), axis=1)
            & np.all(np.isfinite(sb), axis=1)
            & np.isfinite(dc)
            & (depth >= min_contrast * coef[0])
            & (depth >= 6.0 * noise)
            & (np.max(resid, axis=1) < 0.2 * depth + 3.0 * noise)
        )
        c = np.where(ok, np.clip(c + dc, -core, core), c)
        if it >= 1 and np.all(np.abs(dc[ok]) < 1e-3):
            break
    ok &= np.abs(c) < 0.5 * width + 1.0
    if ok.sum() >= 5:
        wm = np.median(wid[ok])
        ok &= np.abs(wid - wm) < 0.35 * wm + 0.3
    return (P + c[:, None] * nrm)[ok], wid[ok]


def _noise_level(grey: np.ndarray) -> float:
    """Robust sensor noise (grey units) from the differences of neighbouring pixels."""
    d = np.diff(grey[:, : min(grey.shape[1], 2000)], axis=1)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def detect_lines(
    image: np.ndarray,
    rims: RimDetection,
    camera: CameraModel | None = None,
    *,
    min_length_px: float = 100.0,
    rim_clearance_px: float = 6.0,
    max_width_px: float = 12.0,
    min_contrast: float = 0.12,
) -> list[BoardLine]:
    """The straight printed lines outside the mirror in the black frame ``image`` (H, W).

    Strokes up to ``max_width_px`` wide in the image and at least ``min_contrast`` (a fraction
    of the board's brightness beside them) darker than the board are found; touching or crossing
    strokes (a square with its diagonals, a cross, an L) are split into their straight lines.

    Returns the lines, longest first; raises :class:`LinesNotFound` if fewer than two are at
    least ``min_length_px`` long, saying what was found instead.
    """
    import cv2

    from ..detect.polygon import to_grey

    grey = to_grey(image)
    h, w = grey.shape
    g32 = grey.astype(np.float32)
    lo, hi = np.percentile(grey, [1, 99])
    span = float(hi - lo)
    noise = _noise_level(grey)
    k = int(2 * np.ceil(max_width_px) + 1)
    se = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    closed = cv2.morphologyEx(g32, cv2.MORPH_CLOSE, se)
    blackhat = closed - g32
    # thin dark structures: darker than their closing by a fraction of the board brightness there
    # (relative: any bit depth, shading) and clearly above the noise
    dark = (blackhat > 0.5 * min_contrast * np.maximum(closed, 1e-6)) & (blackhat > 4.0 * noise + 0.02 * span)
    vv, uu = np.mgrid[0:h, 0:w]
    # exclude the mirror: inside the outer rim plus a clearance (a box first, for speed)
    E = rims.outer.E
    pts = rims.outer.points
    blo = np.floor(pts.min(0) - 3 * rim_clearance_px).astype(int)
    bhi = np.ceil(pts.max(0) + 3 * rim_clearance_px).astype(int)
    r0, r1, c0, c1 = max(blo[1], 0), min(bhi[1], h), max(blo[0], 0), min(bhi[0], w)
    if r1 > r0 and c1 > c0:
        sub = np.c_[uu[r0:r1, c0:c1].ravel(), vv[r0:r1, c0:c1].ravel()].astype(float)
        inside = (sampson_distance(E, sub) < rim_clearance_px).reshape(r1 - r0, c1 - c0)
        dark[r0:r1, c0:c1] &= ~inside
    dark8 = dark.astype(np.uint8)
    dt = cv2.distanceTransform(dark8, cv2.DIST_L2, 5)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(dark8, connectivity=8)
    min_piece = max(15.0, 0.2 * min_length_px)
    st = _Stats()
    pieces: list[BoardLine] = []
    for k in range(1, n):
        bw, bh, area = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT], stats[k, cv2.CC_STAT_AREA]
        if np.hypot(bw, bh) < min_piece or area < 20:
            continue
        st.components += 1
        ys, xs = np.nonzero(lab == k)
        P = np.c_[xs, ys].astype(float)
        # stroke width: twice the distance to the background along the stroke's ridge
        dk = dt[ys, xs]
        width = float(np.clip(2.0 * np.percentile(dk, 90), 1.5, max_width_px))
        U = _undistort(camera, P)
        for p0, u, s0, s1 in _straight_runs(U, width, min_piece):
            st.runs.append(s1 - s0)
            c, wid = _profile_centres(grey, camera, p0, u, s0, s1, width, min_contrast, noise)
            if len(c) < 10:
                continue
            ln = _fit(c, camera)
            if ln is None:
                continue
            ln.width_px = float(np.median(wid))
            st.profiled.append(ln.length_px)
            pieces.append(ln)
    lines = [ln for ln in _merge(pieces) if ln.length_px >= min_length_px]
    lines.sort(key=lambda ln: -ln.length_px)
    if len(lines) < 2:
        raise LinesNotFound(_reason(len(lines), min_length_px, st, pieces), advice=_ADVICE)
    return lines


_ADVICE = (
    "print two orthogonal dark lines (a cross, an L or a square with its diagonals), 1-3 mm "
    "strokes at least a few px wide in the image, on the board next to the mirror, in view"
)


def _reason(found: int, min_length_px: float, st: _Stats, pieces: list[BoardLine]) -> str:
    head = f"found {found} printed line(s) of at least {min_length_px:.0f} px beside the mirror, need 2"
    if st.components == 0:
        return f"{head}: no thin dark stroke on the board outside the mirror"
    if not st.runs:
        return f"{head}: {st.components} dark mark(s) beside the mirror but none has a straight stroke"
    if not pieces:
        return (
            f"{head}: {len(st.runs)} straight stroke(s) (longest {max(st.runs):.0f} px) but their "
            "profiles are not clean dark stripes on a bright board"
        )
    longest = sorted((ln.length_px for ln in _merge(list(pieces))), reverse=True)
    shorter = [f"{v:.0f}" for v in longest[found : found + 3]]
    return f"{head}; the other straight strokes are shorter ({', '.join(shorter)} px)" if shorter else head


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
    if keep.sum() < 10:
        return None
    return _line(points[keep], und[keep])


def _line(points: np.ndarray, und: np.ndarray, width: float = float("nan")) -> BoardLine:
    ln = fit_line(und)
    ext = float(np.ptp((und - und.mean(0)) @ np.array([-ln[1], ln[0]])))
    r = und @ ln[:2] + ln[2]
    return BoardLine(points, ln, ext, float(np.sqrt(np.mean(r**2))), und, width)


def _merge(lines: list[BoardLine]) -> list[BoardLine]:
    """Merge pieces of one printed line (the same image line within 1 degree and 2 px)."""
    out: list[BoardLine] = list(lines)
    i = 0
    while i < len(out):
        for j in range(i + 1, len(out)):
            a, b = out[i], out[j]
            cross = abs(a.line[0] * b.line[1] - a.line[1] * b.line[0])
            mid = np.median(b.undistorted, axis=0)
            if cross < np.sin(np.radians(1.0)) and abs(mid @ a.line[:2] + a.line[2]) < 2.0:
                wab = np.array([a.width_px, b.width_px])
                wd = float(np.median(wab[np.isfinite(wab)])) if np.isfinite(wab).any() else float("nan")
                out[i] = _line(np.r_[a.points, b.points], np.r_[a.undistorted, b.undistorted], wd)
                out.pop(j)
                break
        else:
            i += 1
    return out
