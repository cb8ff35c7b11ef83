"""Sub-pixel edge localisation along profiles.

Images are sampled bilinearly in float64 at arbitrary positions (pixel centres at integer
coordinates). An edge point is where a profile across the edge crosses the mid-level between its
dark and bright plateaus: for a straight edge blurred by any symmetric point-spread function
(pixel area, optics) that level lies exactly on the edge.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def _bilinear_cells(shape: tuple[int, ...], x, y):
    """For positions ``(x, y)`` px in an image of ``shape``: inside mask, the top-left pixel
    ``(x0, y0)`` of each one's 2x2 cell and the fractions ``(a, b)`` within it."""
    h, w = shape[:2]
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1.000001)
    yc = np.clip(y, 0, h - 1.000001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    return inside, x0, y0, xc - x0, yc - y0


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a greyscale ``image`` (H, W) at ``(x, y)`` px; NaN outside the image."""
    img = np.asarray(image)
    inside, x0, y0, a, b = _bilinear_cells(img.shape, x, y)
    f = img.astype(np.float64, copy=False) if img.dtype != np.float64 else img
    v = (
        f[y0, x0] * (1 - a) * (1 - b)
        + f[y0, x0 + 1] * a * (1 - b)
        + f[y0 + 1, x0] * (1 - a) * b
        + f[y0 + 1, x0 + 1] * a * b
    )
    return np.where(inside, v, np.nan)


def edge_crossings(
    image: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    half_width: float = 6.0,
    step: float = 0.25,
    min_contrast: float = 20.0,
    regression_half_width: float = 0.75,
    return_sigma: bool = False,
) -> tuple[np.ndarray, ...]:
    """Locate a dark-to-bright edge along the profile through each of ``points`` (N, 2).

    Each profile runs along ``normals`` (N, 2) (unit, pointing from dark to bright) over
    ``[-half_width, half_width]`` px. The plateaus are the means of the outer quarter of the
    profile on each side; the edge is the crossing of their mid-level nearest the profile centre,
    interpolated linearly between samples and then refined by a straight-line fit of the profile
    within ``regression_half_width`` px of it.

    Returns ``(offsets (N,), ok (N,) bool)``: the signed distance along the normal from each
    point to the edge, and whether the profile had enough contrast and a single clean crossing.
    With ``return_sigma`` also each profile's blur width ``sigma`` (N,) px: the standard deviation
    of the Gaussian blur whose slope at the crossing matches the profile's (for any blur, a
    width proportional to the edge's). ``min_contrast`` is in the image's grey units.
    """
    ts = np.arange(-half_width, half_width + 1e-9, step)
    P = points[:, None, :] + ts[None, :, None] * normals[:, None, :]
    prof = sample_bilinear(image, P[..., 0], P[..., 1])  # (N, T)
    q = max(2, len(ts) // 5)
    dark = np.mean(prof[:, :q], axis=1)
    bright = np.mean(prof[:, -q:], axis=1)
    contrast = bright - dark
    mid = 0.5 * (dark + bright)
    above = prof > mid[:, None]
    # crossings: sample i below, i+1 above
    cross = (~above[:, :-1]) & above[:, 1:]
    n_cross = cross.sum(axis=1)
    centre = len(ts) // 2
    idx = np.where(cross, np.abs(np.arange(len(ts) - 1) - centre + 0.5), np.inf).argmin(axis=1)
    rows = np.arange(len(points))
    p0 = prof[rows, idx]
    p1 = prof[rows, idx + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = (mid - p0) / (p1 - p0)
    t0 = ts[idx] + frac * step
    # Refine: straight-line regression of the profile over a symmetric window about the first
    # estimate. The ramp's nonlinearity is odd about the edge, so it cancels to first order,
    # and using several samples averages the noise.
    k = max(1, round(regression_half_width / step))
    win = np.clip(idx[:, None] + np.arange(-k + 1, k + 1)[None, :], 0, len(ts) - 1)
    tw = ts[win]
    pw = prof[rows[:, None], win]
    tm = tw.mean(axis=1, keepdims=True)
    pm = pw.mean(axis=1, keepdims=True)
    slope = ((tw - tm) * (pw - pm)).sum(axis=1) / ((tw - tm) ** 2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        offsets = tm[:, 0] + (mid - pm[:, 0]) / slope
    offsets = np.where(np.abs(offsets - t0) < step * 2, offsets, t0)
    ok = (contrast > min_contrast) & (n_cross == 1) & np.isfinite(offsets) & np.all(np.isfinite(prof), axis=1)
    if return_sigma:
        with np.errstate(divide="ignore", invalid="ignore"):
            sigma = contrast / (np.sqrt(2 * np.pi) * np.abs(slope))
        return offsets, ok, sigma
    return offsets, ok



def _bilinear_taps(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The four pixel values (..., 4) around each ``(x, y)`` and their bilinear weights (..., 4),
    weights NaN outside the image (:func:`sample_bilinear` is ``sum(values * weights)``)."""
    img = np.asarray(image, float)
    inside, x0, y0, a, b = _bilinear_cells(img.shape, x, y)
    vals = np.stack([img[y0, x0], img[y0, x0 + 1], img[y0 + 1, x0], img[y0 + 1, x0 + 1]], axis=-1)
    wts = np.stack([(1 - a) * (1 - b), a * (1 - b), (1 - a) * b, a * b], axis=-1)
    return vals, np.where(inside[..., None], wts, np.nan)


def _crossing(prof: np.ndarray, ts: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Per row of ``prof`` (N, T), the first upward crossing of ``level`` (N,) nearest the
    profile's centre, interpolated linearly (NaN where there is none)."""
    above = prof > level[:, None]
    cross = (~above[:, :-1]) & above[:, 1:]
    centre = len(ts) // 2
    dist = np.where(cross, np.abs(np.arange(len(ts) - 1) - centre + 0.5), np.inf)
    idx = dist.argmin(axis=1)
    rows = np.arange(len(prof))
    p0, p1 = prof[rows, idx], prof[rows, idx + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ts[idx] + (level - p0) / (p1 - p0) * (ts[1] - ts[0])
    return np.where(np.isfinite(dist[rows, idx]), t, np.nan)


def profile_asymmetry(prof: np.ndarray, ts: np.ndarray, quantile: float = 0.25) -> np.ndarray:
    """How far each profile (N, T) is from odd symmetry about its mid-level crossing (px):
    ``t(q) + t(1 - q) - 2 t(1/2)`` for the crossings ``t`` of the normalised levels ``q`` and
    ``1 - q``. Zero for any edge blurred by a symmetric point-spread function and recorded with a
    linear response; a compressive response (gamma, sRGB) makes it positive along dark-to-bright
    profiles."""
    q = max(2, prof.shape[1] // 5)
    dark = prof[:, :q].mean(axis=1)
    bright = prof[:, -q:].mean(axis=1)
    c = bright - dark
    t_lo = _crossing(prof, ts, dark + quantile * c)
    t_mid = _crossing(prof, ts, dark + 0.5 * c)
    t_hi = _crossing(prof, ts, dark + (1 - quantile) * c)
    return t_lo + t_hi - 2 * t_mid


# The levels 0.1 and 0.9 of the edge step: far enough into the tails that the asymmetry a
# response causes is large against the interpolation and noise errors (0.25/0.75 gave gamma
# estimates off by 30 % at 2 grey levels of noise), near enough to stay on the ramp.
ASYMMETRY_QUANTILE = 0.1
# Consecutive edge profiles averaged before their asymmetry is measured (see
# :func:`estimate_shared_response_gamma`).
PROFILE_BLOCK = 8


def edge_profile_taps(
    image: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    half_width: float = 6.0,
    step: float = 0.25,
) -> tuple[np.ndarray, np.ndarray]:
    """The pixels under the profiles through ``points`` (N, 2) px along unit ``normals`` (N, 2),
    ``half_width`` px either side in ``step`` px: their values on a 0-1 scale (M, T, 4) (``image``
    on the 0-255 scale, clipped at 0) and bilinear weights (M, T, 4), for the M profiles that lie
    wholly inside the image. A profile of the image linearised by ``g`` is
    ``sum(g(values) * weights, axis=-1)``: pixels are linearised before they are interpolated."""
    ts = np.arange(-half_width, half_width + 1e-9, step)
    P = points[:, None, :] + ts[None, :, None] * normals[:, None, :]
    values, weights = _bilinear_taps(image, P[..., 0], P[..., 1])
    good = np.all(np.isfinite(weights[..., 0]), axis=1)
    return np.clip(values[good], 0.0, None) / 255.0, weights[good]


def estimate_response_gamma(
    image: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    half_width: float = 6.0,
    step: float = 0.25,
    bounds: tuple[float, float] = (0.6, 3.2),
) -> float:
    """The exponent ``gamma`` that makes the edges of ``image`` symmetric again.

    ``image`` is on a 0-255 scale with black at 0 (:func:`labtool.detect.polygon.to_grey`); its
    linearised version is ``255 (image / 255) ** gamma``. ``points`` (N, 2) px lie on dark-to-bright
    edges with unit ``normals`` (N, 2) from dark to bright. A blurred straight edge is odd-symmetric
    about its position in linear light whatever the (symmetric) blur; a camera's compressive
    response (sRGB, gamma 1.8-2.4, most JPEGs) bends it, and its mid-level crossing then lies
    off the edge by a fraction of the blur width. ``gamma`` is the root of the mean asymmetry
    (:func:`profile_asymmetry`) of the linearised profiles, found by bisection: no fit of a
    profile model, so no assumption on the blur's shape. Returns 1.0 when the edges are too sharp
    for the response to matter (the image's own asymmetry is within 3 standard errors of zero, or
    it does not fall through zero over ``bounds``) or there are fewer than 20 usable profiles.
    One image's estimate scatters with noise and JPEG (sRGB webcam frames: 1.9 to 2.5);
    :func:`estimate_shared_response_gamma` pools the edges of every view of one camera.
    """
    return estimate_shared_response_gamma([(image, points, normals)], half_width, step, bounds)


def estimate_shared_response_gamma(
    views: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    half_width: float = 6.0,
    step: float = 0.25,
    bounds: tuple[float, float] = (0.6, 3.2),
    max_profiles: int = 6000,
) -> float:
    """One response exponent for several images of the same camera: as
    :func:`estimate_response_gamma` on the pooled edge profiles of ``views``, a sequence of
    ``(image, points, normals)``. Pooling matters: the response is the camera's, not the view's,
    and one view's few hundred profiles under noise and JPEG give an exponent that moves its
    edges by up to a tenth of a pixel. At most ``max_profiles`` profiles are used (evenly
    thinned, every view keeping its share)."""
    ts = np.arange(-half_width, half_width + 1e-9, step)
    taps = [edge_profile_taps(img, P, N, half_width, step) for img, P, N in views if len(P)]
    total = sum(len(v) for v, _ in taps)
    if total > max_profiles:
        keep = max_profiles / total
        taps = [(v[:: max(1, round(1 / keep))], w[:: max(1, round(1 / keep))]) for v, w in taps]
    if not taps:
        return 1.0
    values = np.concatenate([v for v, _ in taps])
    weights = np.concatenate([w for _, w in taps])
    if len(values) < 20:
        return 1.0
    n_blocks = len(values) // PROFILE_BLOCK
    if n_blocks < 12:
        return 1.0

    def blocks(prof: np.ndarray) -> np.ndarray:
        # neighbouring profiles (consecutive points along one edge, each centred on its own edge
        # point) averaged: the 10/90 % crossings of a single noisy profile are biased towards its
        # centre, more on the side the linearisation stretches (3 grey levels of noise on 1 px
        # edges took a pooled gamma-2.2 estimate to 2.8); the mean profile also mixes sub-pixel
        # phases, so its shape is not the interpolation's
        return prof[: n_blocks * PROFILE_BLOCK].reshape(n_blocks, PROFILE_BLOCK, -1).mean(axis=1)

    prof = blocks(np.einsum("ntk,ntk->nt", values, weights))

    def mean_asym(gamma: float) -> float:
        # linearise the pixels, then interpolate: a profile interpolated in the encoded image
        # and linearised afterwards keeps the encoding's straight ramps between pixels
        lin = blocks(np.einsum("ntk,ntk->nt", values**gamma, weights))
        a = profile_asymmetry(lin, ts, ASYMMETRY_QUANTILE)
        a = a[np.isfinite(a)]
        if len(a) < 12:
            return float("nan")
        med = np.median(a)
        mad = 1.4826 * np.median(np.abs(a - med)) + 1e-6
        return float(np.mean(a[np.abs(a - med) < 4 * mad]))

    # Leave a linear camera alone: estimate only when the edges' asymmetry in the image as it
    # is exceeds 3 standard errors (neighbouring profiles share pixels: a third of them count).
    a1 = profile_asymmetry(prof, ts, ASYMMETRY_QUANTILE)
    a1 = a1[np.isfinite(a1)]
    if len(a1) < 12 or abs(np.mean(a1)) < 3 * np.std(a1) / np.sqrt(len(a1)):
        return 1.0
    return first_approach_root(mean_asym, bounds)


def first_approach_root(mean_asym: Callable[[float], float], bounds: tuple[float, float]) -> float:
    """The response exponent where the edges' asymmetry ``mean_asym(gamma)`` (px) first comes
    down to zero, going from 1 (no linearisation) towards the side the asymmetry at 1 points to.

    Near its root the asymmetry is flat, and on sharp edges (blur under 1 px) it wobbles about
    zero by a few thousandths of a pixel (sampling, trimming): sRGB views gave two minima, at
    2.3 and 3.1, and which one a root search found depended on the noise. Here the root is
    extrapolated from where the asymmetry is still clearly away from zero: on a 0.1 grid, the
    first exponent whose asymmetry is within a tenth of the asymmetry at 1, and the straight line
    through it and the previous grid point taken to zero (never more than 0.3 beyond it), or the
    first sign change if it comes first. 1.0 if the asymmetry never comes down that far over
    ``bounds``. (A line fitted to more of the falling branch scattered less but fell short of
    the root on these convex curves: gamma 2.2 edges came out 2.14 instead of 2.21.)"""
    a_one = mean_asym(1.0)
    if not np.isfinite(a_one) or a_one == 0.0:
        return 1.0
    sign = 1.0 if a_one > 0 else -1.0
    step = 0.1 * sign
    tol = 0.1 * abs(a_one)
    g_prev, v_prev = 1.0, abs(a_one)
    g = 1.0 + step
    while bounds[0] - 1e-9 <= g <= bounds[1] + 1e-9:
        v = sign * mean_asym(g)
        if not np.isfinite(v):
            return 1.0
        if v <= 0:  # crossed before coming within the tolerance: interpolate the crossing
            return float(g_prev + (g - g_prev) * v_prev / (v_prev - v))
        if v <= tol:
            slope = (v - v_prev) / (g - g_prev)
            root = g - v / slope if slope * sign < 0 else g
            lo, hi = sorted((g, g + 3 * step))
            return float(np.clip(root, lo, hi))
        g_prev, v_prev = g, v
        g = round(g + step, 10)
    return 1.0


def asymmetry_root(
    mean_asym: Callable[[float], float], bounds: tuple[float, float], *, touching: bool
) -> float:
    """The response exponent where ``mean_asym(gamma)`` (px) first falls through zero on a
    0.1-step grid over ``bounds``, refined by bisection; 1.0 if it never does (or turns NaN).
    The asymmetry falls through zero at the response's exponent; far beyond it, where the ink's
    level is crushed to black, it can rise again, hence the first falling zero. ``touching``:
    where there is no sign change (noise keeps the asymmetry just above 0), take the exponent
    where it is smallest if that removes most of it (parabola through the grid minimum)."""
    grid = np.arange(bounds[0], bounds[1] + 1e-9, 0.1)
    vals = np.array([mean_asym(g) for g in grid])
    falls = np.flatnonzero((vals[:-1] > 0) & (vals[1:] <= 0))
    if len(falls) == 0:
        finite = np.isfinite(vals)
        if not touching or not finite.any():
            return 1.0
        i = int(np.nanargmin(np.where(finite, np.abs(vals), np.inf)))
        a_one = abs(mean_asym(1.0))
        if not abs(vals[i]) < 0.25 * a_one or i in (0, len(grid) - 1):
            return 1.0
        y0, y1, y2 = np.abs(vals[i - 1 : i + 2])
        den = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / den if den > 0 else 0.0
        return float(grid[i] + np.clip(shift, -1, 1) * (grid[1] - grid[0]))
    lo, hi = float(grid[falls[0]]), float(grid[falls[0] + 1])
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        a_mid = mean_asym(mid)
        if not np.isfinite(a_mid):
            return 1.0
        if a_mid > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def residual_asymmetry(
    image: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    gamma: float = 1.0,
    half_width: float = 6.0,
    step: float = 0.25,
) -> float:
    """Mean asymmetry (px, :func:`profile_asymmetry` at the 10/90 % levels) of the edge profiles
    through ``points`` (N, 2) along the dark-to-bright ``normals``, after linearising ``image``
    (0-255 scale) with ``gamma``. Near 0 when the edges are located in linear light; a clearly
    non-zero value means the camera's response is not a power law (an S-shaped tone curve) and
    the edge positions may be biased by a fraction of the blur width. NaN without usable
    profiles."""
    ts = np.arange(-half_width, half_width + 1e-9, step)
    values, weights = edge_profile_taps(image, points, normals, half_width, step)
    lin = np.einsum("ntk,ntk->nt", values**gamma, weights)
    a = profile_asymmetry(lin, ts, ASYMMETRY_QUANTILE) if len(lin) else np.zeros(0)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if len(a) >= 20 else float("nan")
