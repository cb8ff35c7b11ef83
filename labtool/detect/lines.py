"""Straight printed lines for distortion estimation: the extended-edge dodecagon (book Fig. 3.18).

Pipeline:

1. a grey-level closing (a max filter then a min filter) wipes out the thin extension strokes and
   leaves the filled dodecagon, whose vertices :func:`labtool.detect.polygon.detect_polygon`
   finds; the closing keeps straight edges in place;
2. *central* points of each side: sub-pixel edge points of the dodecagon's side on the original
   image, between 15 % and 85 % of the side (away from the corners, where the neighbouring
   strokes start);
3. *outer* points: each stroke is followed outwards from both vertices along its predicted
   direction (a quadratic through the points found so far, so it follows the bend of lens
   distortion). Each profile across the stroke is fitted with a blurred bar (paper level, depth,
   centre, width, Gaussian blur), which locates the stroke's two edges without the bias a
   mid-level crossing has on a thin stroke; profiles whose valley is too wide (another stroke
   crossing) are skipped, and the stroke ends where the valley is lost.

The pattern draws each extension as a stroke of width ``w`` centred on the side's line and over
its whole length, so the filled dodecagon's visible side is the line shifted by ``w / 2``
outwards, which is exactly the stroke's *outer* edge. The outer points are therefore the
strokes' outer edges: each side's central and outer points lie on one straight printed line.
Conventions: pixels with centres at integer coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import geometry as g
from ..errors import DegenerateInputError
from .polygon import PolygonDetectorConfig, detect_polygon, to_grey
from .subpixel import edge_crossings, sample_bilinear


@dataclass
class LineObservation:
    """One straight line in one image (px).

    central: (N, 2) points between the line's two vertices (near the centre; fit the line).
    outer: (M, 2) points on the extensions beyond both vertices (constrain the distortion).
    name: a label for reports, e.g. ``"view03/side07"``.
    """

    central: np.ndarray
    outer: np.ndarray
    name: str = ""

    def all_points(self) -> np.ndarray:
        return np.vstack([self.central, self.outer])


def straightness(groups: Sequence[np.ndarray]) -> tuple[float, np.ndarray]:
    """Plumb-line residual: a TLS line per group of points (N_j, 2), RMS distance (px) overall.

    Returns ``(rms_px, per_group_rms_px)``.
    """
    per, sq, n = [], 0.0, 0
    for pts in groups:
        if len(pts) < 3:
            per.append(np.nan)
            continue
        d = g.point_line_distance(pts, g.fit_line(pts))
        per.append(float(np.sqrt(np.mean(d**2))))
        sq += float(d @ d)
        n += len(d)
    if n == 0:
        raise DegenerateInputError("no line has 3 or more points for the straightness check")
    return float(np.sqrt(sq / n)), np.array(per)


@dataclass(frozen=True)
class LineDetectorConfig:
    """Settings of :func:`detect_extended_edges`.

    closing_px: side of the square closing window (px); larger than the stroke width in the image.
    step_px: spacing of the profiles along a stroke.
    half_width_px: half length of a profile across a stroke.
    max_lost: the stroke ends after this many consecutive profiles without a clean valley.
    start_px: tracking starts this far beyond the vertex (clear of the corner).
    min_contrast: grey levels between ink and paper.
    """

    closing_px: tuple[int, ...] = (9, 15, 25)
    step_px: float = 2.0
    half_width_px: float = 6.0
    max_lost: int = 8
    start_px: float = 10.0
    min_contrast: float = 20.0


@dataclass
class ExtendedEdgeDetection:
    """Result of :func:`detect_extended_edges`: ``lines`` (one per side, with central and outer
    points), the dodecagon ``vertices`` (12, 2) px, and ``ok``/``reason``."""

    ok: bool
    reason: str = ""
    lines: list[LineObservation] = field(default_factory=list)
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __bool__(self) -> bool:
        return self.ok


def detect_extended_edges(
    image: np.ndarray, config: LineDetectorConfig = LineDetectorConfig(), name: str = ""
) -> ExtendedEdgeDetection:
    """Detect the extended-edge dodecagon and the points of its 12 straight lines (px)."""
    import cv2

    grey = to_grey(image)
    det = None
    for k in config.closing_px:
        closed = cv2.morphologyEx(grey.astype(np.float32), cv2.MORPH_CLOSE, np.ones((k, k), np.uint8))
        det = detect_polygon(closed, PolygonDetectorConfig(curved_sides=True))
        if det.ok:
            break
    if det is None or not det.ok:
        return ExtendedEdgeDetection(False, f"no dodecagon found ({det.reason if det else 'no image'})")
    V = det.vertices
    n = len(V)
    lines = []
    for k in range(n):
        p, q = V[k], V[(k + 1) % n]
        L = np.linalg.norm(q - p)
        d = (q - p) / L
        nrm = np.array([-d[1], d[0]])  # outward (vertices have a negative naive signed area)
        s = np.arange(0.15 * L, 0.85 * L, 1.0)
        pts = p + s[:, None] * d
        off, ok = edge_crossings(grey, pts, np.broadcast_to(nrm, pts.shape), min_contrast=config.min_contrast)
        central = pts[ok] + off[ok, None] * nrm
        # outward normal nrm = (-d_y, d_x): +1 side going forward along d, -1 going backward
        outer = [_track(grey, q, d, config, 1.0), _track(grey, p, -d, config, -1.0)]
        lines.append(
            LineObservation(central, np.vstack(outer), f"{name}side{k:02d}" if name else f"side{k:02d}")
        )
    n_ok = sum(len(ln.central) >= 10 and len(ln.outer) >= 10 for ln in lines)
    if n_ok < 6:
        return ExtendedEdgeDetection(
            False, f"only {n_ok} of {n} extended edges were traced: is the whole sheet in view and in focus?"
        )
    return ExtendedEdgeDetection(True, "", lines, V)


def _track(
    grey: np.ndarray, start: np.ndarray, direction: np.ndarray, config: LineDetectorConfig, side: float
) -> np.ndarray:
    """Edge points (M, 2) of a dark stroke leaving ``start`` along ``direction`` (unit): its edge
    on the side ``side * (-d_y, d_x)`` (+1 or -1) of the direction of travel."""
    h, w = grey.shape
    found: list[np.ndarray] = []
    samples: list[tuple] = []
    widths: list[float] = []
    d = direction.copy()
    pos = start + config.start_px * d
    lost = 0
    hw = config.half_width_px
    ts = np.arange(-hw, hw + 1e-9, 0.25)
    while lost <= config.max_lost:
        if not (hw < pos[0] < w - 1 - hw and hw < pos[1] < h - 1 - hw):
            break
        nrm = np.array([-d[1], d[0]])
        P = pos + ts[:, None] * nrm
        prof = sample_bilinear(grey, P[:, 0], P[:, 1])
        centre, width = _valley(prof, ts, config.min_contrast)
        ok = centre is not None and (len(widths) < 5 or width < 1.6 * np.median(widths))
        if ok:
            found.append(pos + centre * nrm)
            samples.append((pos.copy(), nrm, prof, centre, width))
            widths.append(width)
            lost = 0
        else:
            lost += 1
        # predict the next position from the points so far (quadratic along the stroke)
        if len(found) >= 8:
            F = np.array(found[-40:])
            o = F[0]
            u = F[-1] - F[0]
            u /= np.linalg.norm(u)
            v = np.array([-u[1], u[0]])
            a, b = (F - o) @ u, (F - o) @ v
            coef = np.polyfit(a, b, 2 if len(F) >= 15 else 1)
            a_next = a[-1] + config.step_px * (lost + 1)
            b_next = np.polyval(coef, a_next)
            slope = np.polyval(np.polyder(coef), a_next)
            d = (u + slope * v) / np.hypot(1.0, slope)
            pos = o + a_next * u + b_next * v
        else:
            pos = (found[-1] if found and ok else pos) + config.step_px * d
    if not samples:
        return np.zeros((0, 2))
    pos, nrm, prof, c0, w0 = (np.array(v) for v in zip(*samples, strict=True))
    c, wid, ok = _fit_bars(prof, ts, c0, w0)
    return (pos + (c + side * 0.5 * wid)[:, None] * nrm)[ok]


def _valley(prof: np.ndarray, ts: np.ndarray, min_contrast: float) -> tuple[float | None, float]:
    """Centre (offset along the profile) and width (px) of a single dark valley, or ``(None, 0)``."""
    if not np.all(np.isfinite(prof)):
        return None, 0.0
    bright = float(np.percentile(prof, 85))
    dark = float(prof.min())
    if bright - dark < min_contrast:
        return None, 0.0
    below = prof < 0.5 * (bright + dark)
    if below[0] or below[-1]:  # the valley reaches the profile's end: too wide or off-centre
        return None, 0.0
    edges = np.flatnonzero(np.diff(below.astype(int)))
    if len(edges) != 2:  # not exactly one valley
        return None, 0.0
    i0, i1 = edges[0] + 1, edges[1] + 1
    step = ts[1] - ts[0]
    lo, hi = max(0, i0 - round(1.5 / step)), min(len(ts), i1 + round(1.5 / step))
    wgt = np.clip(bright - prof[lo:hi], 0, None)
    return float(np.sum(wgt * ts[lo:hi]) / np.sum(wgt)), float((i1 - i0) * step)


def _fit_bars(
    prof: np.ndarray, ts: np.ndarray, c0: np.ndarray, w0: np.ndarray, iterations: int = 25
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt fits, vectorised over profiles (N, T), of a Gaussian-blurred bar
    ``paper - A [Phi((t - c + w/2)/s) - Phi((t - c - w/2)/s)]``.

    Returns the centres ``c`` (N,), widths ``w`` (N,) in px along the profiles, and ``ok`` (N,).
    """
    from scipy.special import ndtr

    n = len(prof)
    hi = np.percentile(prof, 90, axis=1)
    x = np.column_stack([hi, hi - prof.min(axis=1), c0, np.maximum(w0, 1.0), np.full(n, 0.8)])
    lam = np.full(n, 1e-3)
    k = 1 / np.sqrt(2 * np.pi)

    def model(x):
        P, A, c, w, s = (x[:, i : i + 1] for i in range(5))
        a, b = (ts - c + w / 2) / s, (ts - c - w / 2) / s
        pa, pb = k * np.exp(-0.5 * a * a), k * np.exp(-0.5 * b * b)
        box = ndtr(a) - ndtr(b)
        J = np.stack(
            [np.ones_like(a), -box, A * (pa - pb) / s, -A * (pa + pb) / (2 * s), A * (a * pa - b * pb) / s],
            axis=-1,
        )
        return P - A * box - prof, J

    r, J = model(x)
    cost = np.sum(r * r, axis=1)
    for _ in range(iterations):
        H = np.einsum("nti,ntj->nij", J, J)
        g = np.einsum("nti,nt->ni", J, r)
        D = np.einsum("nii->ni", H) + 1e-12
        step = -np.linalg.solve(H + lam[:, None, None] * np.einsum("ni,ij->nij", D, np.eye(5)), g[..., None])[
            ..., 0
        ]
        xn = x + step
        valid = (xn[:, 3] > 0) & (xn[:, 4] > 0.05)
        xn[~valid] = x[~valid]
        rn, Jn = model(xn)
        cn = np.sum(rn * rn, axis=1)
        better = valid & (cn < cost)
        x[better], r[better], J[better], cost[better] = xn[better], rn[better], Jn[better], cn[better]
        lam = np.where(better, lam * 0.3, lam * 10)
    ok = (x[:, 3] > 0.3) & (x[:, 3] < 2 * ts[-1]) & (x[:, 4] > 0.05) & (x[:, 4] < 5) & (x[:, 1] > 0)
    ok &= np.abs(x[:, 2] - c0) < 1.0
    return x[:, 2], x[:, 3], ok


def lines_from_points(
    point_lists: Sequence[np.ndarray],
    centre: tuple[float, float],
    name: str = "",
    central_fraction: float = 0.4,
) -> list[LineObservation]:
    """Observations from straight edges selected by the operator: point lists (N_j, 2) px.

    The ``central_fraction`` of each line's points nearest to the distortion ``centre`` fit the
    line, the rest constrain the distortion (as the dodecagon's sides and extensions do).
    Raises :class:`DegenerateInputError` for a line with fewer than 5 points.
    """
    out = []
    for j, pts in enumerate(point_lists):
        P = np.asarray(pts, float).reshape(-1, 2)
        if len(P) < 5:
            raise DegenerateInputError(
                f"line {j} of {name or 'the list'} has {len(P)} points, need at least 5",
                advice="select each straight edge with 5 or more points along its whole length",
            )
        order = np.argsort(np.linalg.norm(P - np.asarray(centre), axis=1))
        k = max(2, round(central_fraction * len(P)))
        out.append(LineObservation(P[order[:k]], P[order[k:]], f"{name}line{j:02d}"))
    return out
