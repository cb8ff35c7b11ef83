"""Find the edges of printed circles (imaged as ellipses) with sub-pixel edge points and conic fits.

Works on labtool's circle patterns and on other printed circle targets: filled discs, rings and
outlines (any stroke wide enough to show two edges, about 1.5 px or more in the image), any
radii, dark ink on a light background, crossing or nested.

Pipeline:

1. threshold at the mid grey level -> contours of every dark region and of every hole;
2. split each contour into arcs at its corners (where two circles' edges meet: an abrupt turn
   of the contour's tangent), drop a few pixels at each end (ambiguous near a crossing), and
   note each arc's polarity (ink on the concave side or not);
3. group arcs of the same polarity lying on one ellipse (the longest arcs first, then every arc
   whose points fit the group's conic), which reassembles a circle cut by a crossing;
4. per group, sub-pixel edge points on profiles across the edge along the conic's normal
   (:func:`labtool.detect.subpixel.edge_crossings`, the profile length limited by the ink
   and paper widths so a thin stroke's other edge stays out), and a robust conic fit to those
   edge points (not to blob centroids: unbiased under perspective); the fit residual is kept.

Pattern-level helpers identify the ellipses of the book's two patterns and order them:
:func:`find_concentric` (inner to outer) and :func:`find_intersecting`.
Conventions: pixels with centres at integer coordinates; conics as :mod:`labtool.geometry.conics`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .. import geometry as g
from ..errors import DegenerateInputError
from .polygon import to_grey
from .subpixel import sample_bilinear


@dataclass(frozen=True)
class EllipseDetectorConfig:
    """Detector settings.

    min_axis_px: ellipses with a smaller semi-minor axis are ignored.
    min_contrast: grey levels between ink and paper.
    corner_deg: a contour turning by more than this within a few pixels has a corner there.
    corner_clearance_px: contour points this close to a corner are dropped.
    min_arc_px: shorter arcs are ignored.
    group_tol_px: an arc joins a group if its points lie this close (median) to the group's conic.
    max_rms_px: edges whose sub-pixel conic-fit residual exceeds this are rejected (lens
        distortion bends large circles away from a conic, so keep this loose).
    min_coverage_deg: edges seen over a smaller angle about their centre are rejected.
    border_px: contour points this close to the image border are ignored.
    """

    min_axis_px: float = 8.0
    min_contrast: float = 25.0
    corner_deg: float = 25.0
    corner_clearance_px: float = 5.0
    min_arc_px: float = 25.0
    group_tol_px: float = 1.5
    max_rms_px: float = 1.0
    min_coverage_deg: float = 100.0
    border_px: int = 3


@dataclass
class DetectedEllipse:
    """One circle edge seen as an ellipse.

    conic: (3, 3) unit-Frobenius, interior negative. points: (M, 2) sub-pixel edge points (px).
    rms_px: RMS geometric (Sampson) distance of ``points`` to ``conic``.
    dark_inside: True if the ink is inside the edge (a disc's edge, a ring's outer edge).
    centre (2,), axes (a >= b) px, angle rad: the ellipse's parameters (its centre is *not* the
    imaged circle centre under perspective). coverage_deg: angular span of the points about
    the centre (360 for an uninterrupted edge).
    """

    conic: np.ndarray
    points: np.ndarray
    rms_px: float
    dark_inside: bool
    centre: np.ndarray
    axes: tuple[float, float]
    angle: float
    coverage_deg: float

    @property
    def area(self) -> float:
        return float(np.pi * self.axes[0] * self.axes[1])


@dataclass
class EllipseDetection:
    """Result of :func:`detect_ellipses`: every ellipse edge found, largest first."""

    ok: bool
    reason: str = ""
    ellipses: list[DetectedEllipse] = field(default_factory=list)

    def __bool__(self) -> bool:
        return self.ok


def detect_ellipses(
    image: np.ndarray, config: EllipseDetectorConfig = EllipseDetectorConfig()
) -> EllipseDetection:
    """Detect ellipse edges in ``image`` (grey or colour, any integer or float type)."""
    import cv2

    grey = to_grey(image)
    lo, hi = np.percentile(grey, [1, 99])
    if hi - lo < config.min_contrast:
        return EllipseDetection(False, f"no pattern: the image has no contrast (grey {lo:.0f}-{hi:.0f})")
    mask = (grey < lo + 0.5 * (hi - lo)).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    arcs: list[_Arc] = []
    min_len = 2 * np.pi * config.min_axis_px
    for c in contours:
        if len(c) >= min_len:
            arcs.extend(_split_arcs(c[:, 0, :].astype(float), mask, config))
    found = []
    for group in _group_arcs(arcs, config):
        e = _refine(grey, mask, group, config)
        if e is not None:
            found.append(e)
    found.sort(key=lambda e: -e.area)
    if not found:
        return EllipseDetection(
            False, "no circle edges found: no dark disc, ring or outline on a light background"
        )
    return EllipseDetection(True, "", found)


@dataclass
class _Arc:
    points: np.ndarray  # (N, 2) pixel-level contour points
    dark_inside: bool


def _split_arcs(pts: np.ndarray, mask: np.ndarray, config: EllipseDetectorConfig) -> list[_Arc]:
    """Cut a closed contour at its corners; each piece with its polarity."""
    h, w = mask.shape
    n = len(pts)
    k = 4
    sm = _smooth_closed(pts, 1.5)
    d1 = sm - np.roll(sm, k, axis=0)
    d2 = np.roll(sm, -k, axis=0) - sm
    turn = np.arctan2(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0], np.sum(d1 * d2, axis=1))
    base = _running_median_closed(turn, 6 * k + 1)
    dev = np.abs(turn - base)
    corner = dev > np.deg2rad(config.corner_deg)
    border = (
        (pts[:, 0] < config.border_px)
        | (pts[:, 1] < config.border_px)
        | (pts[:, 0] > w - 1 - config.border_px)
        | (pts[:, 1] > h - 1 - config.border_px)
    )
    bad = corner | border
    if bad.any():  # widen by the clearance
        r = int(np.ceil(config.corner_clearance_px))
        idx = np.flatnonzero(bad)
        widened = np.zeros(n, bool)
        for off in range(-r, r + 1):
            widened[(idx + off) % n] = True
        bad = widened
    # polarity from the mask: is the ink on the side the contour curves towards?
    tang = np.roll(sm, -2, axis=0) - np.roll(sm, 2, axis=0)
    nrm = np.c_[-tang[:, 1], tang[:, 0]] / np.maximum(np.linalg.norm(tang, axis=1), 1e-9)[:, None]
    concave = np.sign(turn)[:, None] * nrm  # points to the centre of curvature
    probe = np.rint(sm + 2.0 * concave).astype(int)
    probe[:, 0] = np.clip(probe[:, 0], 0, w - 1)
    probe[:, 1] = np.clip(probe[:, 1], 0, h - 1)
    ink_concave = mask[probe[:, 1], probe[:, 0]] > 0
    runs = _runs(~bad)
    out = []
    for i0, i1 in runs:
        idx = np.arange(i0, i1) % n
        if len(idx) < config.min_arc_px:
            continue
        out.append(_Arc(pts[idx], bool(np.mean(ink_concave[idx]) > 0.5)))
    return out


def _smooth_closed(pts: np.ndarray, sigma: float) -> np.ndarray:
    r = int(3 * sigma)
    x = np.arange(-r, r + 1)
    kern = np.exp(-0.5 * (x / sigma) ** 2)
    kern /= kern.sum()
    pad = np.vstack([pts[-r:], pts, pts[:r]])
    return np.c_[np.convolve(pad[:, 0], kern, "valid"), np.convolve(pad[:, 1], kern, "valid")]


def _running_median_closed(x: np.ndarray, width: int) -> np.ndarray:
    from scipy.ndimage import median_filter

    return median_filter(x, size=width, mode="wrap")


def _runs(good: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a closed (cyclic) boolean array as (start, stop) index pairs."""
    n = len(good)
    if good.all():
        return [(0, n)]
    if not good.any():
        return []
    start = int(np.argmin(good))  # a False: start scanning after it
    runs, i = [], start
    for _ in range(n):
        i = (i + 1) % n
        if good[i] and not good[(i - 1) % n]:
            j = i
            while good[j % n]:
                j += 1
            runs.append((i, j))
    return runs


def _group_arcs(arcs: list[_Arc], config: EllipseDetectorConfig) -> list[tuple[np.ndarray, bool]]:
    """Arcs of the same polarity on one ellipse, joined: (points, dark_inside) per group."""
    order = sorted(range(len(arcs)), key=lambda i: -len(arcs[i].points))
    taken = np.zeros(len(arcs), bool)
    groups = []
    for i in order:
        if taken[i]:
            continue
        pts = arcs[i].points
        try:
            E = g.fit_conic(pts)
        except DegenerateInputError:
            continue
        if not g.is_ellipse(E):
            continue
        taken[i] = True
        members = [pts]
        for j in order:
            if taken[j] or arcs[j].dark_inside != arcs[i].dark_inside:
                continue
            d = np.abs(g.sampson_distance(E, arcs[j].points))
            if np.median(d) < config.group_tol_px:
                members.append(arcs[j].points)
                taken[j] = True
                E = g.fit_conic(np.vstack(members))
        groups.append((np.vstack(members), arcs[i].dark_inside))
    return groups


def _run_length(mask: np.ndarray, pts: np.ndarray, dirs: np.ndarray, want_ink: bool, reach: int = 8) -> float:
    """Median number of pixels from ``pts`` along ``dirs`` that stay ink (or paper)."""
    h, w = mask.shape
    count = np.zeros(len(pts))
    alive = np.ones(len(pts), bool)
    for s in range(1, reach + 1):
        q = np.rint(pts + s * dirs).astype(int)
        inside = (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
        val = np.zeros(len(pts), bool)
        val[inside] = (mask[q[inside, 1], q[inside, 0]] > 0) == want_ink
        alive &= val
        count += alive
    return float(np.median(count))


def _refine(grey, mask, group, config) -> DetectedEllipse | None:
    """Sub-pixel edge points along the group's conic normals and a robust conic fit to them."""
    pts, dark_inside = group
    try:
        E = g.fit_conic(pts)
    except DegenerateInputError:
        return None
    if not g.is_ellipse(E):
        return None
    centre, a, b, _ = g.ellipse_parameters(E)
    if b < config.min_axis_px:
        return None
    sample = pts
    for _ in range(2):
        m = np.c_[sample, np.ones(len(sample))]
        grad = (m @ E)[:, :2]
        out = grad / np.linalg.norm(grad, axis=1, keepdims=True)  # outward normals
        nrm = out if dark_inside else -out  # from ink to paper
        # project the samples onto the current conic (one Newton step along the normal)
        sample = sample - g.sampson_distance(E, sample)[:, None] * out
        ink_w = _run_length(mask, sample - 0.5 * nrm, -nrm, True)
        paper_w = _run_length(mask, sample + 0.5 * nrm, nrm, False)
        dk = float(np.clip(ink_w, 1.0, 6.0))
        br = float(np.clip(paper_w, 1.0, 6.0))
        off, ok, sigma = _edge_offsets(grey, sample, nrm, dk, br, config.min_contrast, return_blur=True)
        if ok.sum() < 12:
            return None
        edge = sample[ok] + off[ok][:, None] * nrm[ok]
        edge = _unbend(E, edge, float(np.nanmedian(sigma[ok])))
        E, keep = _robust_fit(edge)
        if E is None:
            return None
        sample = edge[keep]
    edge = sample
    d = g.sampson_distance(E, edge)
    rms = float(np.sqrt(np.mean(d**2)))
    if rms > config.max_rms_px:
        return None
    centre, a, b, angle = g.ellipse_parameters(E)
    coverage = _coverage(E, edge)
    if b < config.min_axis_px or coverage < config.min_coverage_deg:
        return None
    return DetectedEllipse(E, edge, rms, dark_inside, centre, (a, b), angle, coverage)


def _unbend(E: np.ndarray, edge: np.ndarray, sigma: float) -> np.ndarray:
    """Undo the blur's shrinking of a curved edge.

    Blurring a curved edge by a symmetric kernel of variance ``sigma^2`` moves its mid-level
    contour towards the centre of curvature by ``sigma^2 kappa / 2`` to first order (exact for a
    Gaussian-blurred disc: the Marcum-Q level set), for a dark disc and a light hole alike. The
    edge points (N, 2) are moved back outwards along the ellipse ``E``'s normals, with ``kappa`` the
    ellipse's curvature at each point.
    """
    if not np.isfinite(sigma) or sigma <= 0 or sigma > 5:
        return edge
    centre, a, b, phi = g.ellipse_parameters(E)
    c, s = np.cos(phi), np.sin(phi)
    d = edge - centre
    x, y = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    t = np.arctan2(y / b, x / a)
    kappa = a * b / (a * a * np.sin(t) ** 2 + b * b * np.cos(t) ** 2) ** 1.5
    grad = (np.c_[edge, np.ones(len(edge))] @ E)[:, :2]
    out = grad / np.linalg.norm(grad, axis=1, keepdims=True)
    return edge + (0.5 * sigma**2 * kappa)[:, None] * out


def _robust_fit(points: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    keep = np.ones(len(points), bool)
    E = None
    for _ in range(4):
        if keep.sum() < 12:
            return None, keep
        E = g.fit_conic(points[keep])
        if not g.is_ellipse(E):
            return None, keep
        r = g.sampson_distance(E, points)
        mad = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-3
        new = np.abs(r) < max(4 * mad, 0.05)
        if np.array_equal(new, keep):
            break
        keep = new
    return E, keep


def _coverage(E: np.ndarray, pts: np.ndarray) -> float:
    """Angular span (degrees) of ``pts`` about the ellipse centre, in the ellipse's own frame."""
    centre, a, b, phi = g.ellipse_parameters(E)
    d = pts - centre
    c, s = np.cos(phi), np.sin(phi)
    t = np.sort(np.arctan2((-s * d[:, 0] + c * d[:, 1]) / b, (c * d[:, 0] + s * d[:, 1]) / a))
    gaps = np.diff(np.r_[t, t[0] + 2 * np.pi])
    return float(np.degrees(2 * np.pi - gaps.max()))


def _edge_offsets(
    grey: np.ndarray,
    pts: np.ndarray,
    nrm: np.ndarray,
    ink_px: float,
    paper_px: float,
    min_contrast: float,
    step: float = 0.25,
    return_blur: bool = False,
) -> tuple[np.ndarray, ...]:
    """Offsets (N,) along ``nrm`` (ink to paper) of the mid-level crossing on profiles through ``pts``.

    As :func:`labtool.detect.subpixel.edge_crossings`, but the profile runs ``ink_px`` into the ink
    and ``paper_px`` into the paper, and the two levels are the means of the darkest and the
    brightest sixth of the profile when either side is narrow (a thin stroke's dark level is its
    core, not a blurred average), else of the profile's outer sixths. Returns ``(offsets, ok)``,
    and with ``return_blur`` also each profile's edge blur ``sigma`` (px): the Gaussian width
    whose slope at the crossing matches the profile's.
    """
    ts = np.arange(-ink_px, paper_px + 1e-9, step)
    P = pts[:, None, :] + ts[None, :, None] * nrm[:, None, :]
    prof = sample_bilinear(grey, P[..., 0], P[..., 1])
    q = max(2, len(ts) // 6)
    if min(ink_px, paper_px) >= 5.5:  # wide plateaus on both sides: their outer parts
        dark, bright = prof[:, :q].mean(axis=1), prof[:, -q:].mean(axis=1)
    else:
        srt = np.sort(np.nan_to_num(prof, nan=np.nanmean(prof)), axis=1)
        dark, bright = srt[:, :q].mean(axis=1), srt[:, -q:].mean(axis=1)
    mid = 0.5 * (dark + bright)
    above = prof > mid[:, None]
    cross = (~above[:, :-1]) & above[:, 1:]
    n_cross = cross.sum(axis=1)
    centre = int(np.argmin(np.abs(ts)))
    idx = np.where(cross, np.abs(np.arange(len(ts) - 1) - centre + 0.5), np.inf).argmin(axis=1)
    rows = np.arange(len(pts))
    p0, p1 = prof[rows, idx], prof[rows, idx + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = ts[idx] + (mid - p0) / (p1 - p0) * step
    k = 3  # straight-line regression of the profile within 0.75 px of the first estimate
    win = np.clip(idx[:, None] + np.arange(-k + 1, k + 1)[None, :], 0, len(ts) - 1)
    tw, pw = ts[win], prof[rows[:, None], win]
    tm, pm = tw.mean(axis=1, keepdims=True), pw.mean(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = ((tw - tm) * (pw - pm)).sum(axis=1) / ((tw - tm) ** 2).sum(axis=1)
        off = tm[:, 0] + (mid - pm[:, 0]) / slope
    off = np.where(np.abs(off - t0) < 2 * step, off, t0)
    ok = (
        (bright - dark > min_contrast) & (n_cross == 1) & np.isfinite(off) & np.all(np.isfinite(prof), axis=1)
    )
    if return_blur:
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = (bright - dark) / (np.sqrt(2 * np.pi) * np.abs(slope))
        return off, ok, sigma
    return off, ok


def concentric_groups(ellipses: list[DetectedEllipse], max_split: float = 0.05) -> list[list[int]]:
    """Indices of mutually concentric ellipse edges (e.g. the edges of one ring or outline), each
    group ordered inner to outer, largest group first.

    Two nested edges are concentric when the pencil eigenproblem of
    :func:`labtool.geometry.conic_pencil.concentric_centre` has a nearly double eigenvalue
    (``split < max_split``) and its centre lies inside the inner edge.
    """
    from ..geometry.conic_pencil import concentric_centre

    n = len(ellipses)
    order = sorted(range(n), key=lambda i: ellipses[i].area)
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for a in range(n):
        for b in range(a + 1, n):
            i, j = order[a], order[b]  # i smaller
            ei, ej = ellipses[i], ellipses[j]
            ci = np.r_[ei.centre, 1.0]
            if ci @ ej.conic @ ci >= 0:  # the inner centre must lie inside the outer edge
                continue
            try:
                sol = concentric_centre(ei.conic, ej.conic)
            except DegenerateInputError:
                continue
            c = np.r_[sol.centre, 1.0]
            if sol.split < max_split and c @ ei.conic @ c < 0:
                parent[root(i)] = root(j)
    groups: dict[int, list[int]] = {}
    for i in order:
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values(), key=lambda grp: (-len(grp), -ellipses[grp[-1]].area))
