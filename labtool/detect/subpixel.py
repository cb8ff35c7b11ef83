"""Sub-pixel edge localisation along profiles.

Images are sampled bilinearly in float64 at arbitrary positions (pixel centres at integer
coordinates). An edge point is where a profile across the edge crosses the mid-level between its
dark and bright plateaus: for a straight edge blurred by any symmetric point-spread function
(pixel area, optics) that level lies exactly on the edge.
"""

from __future__ import annotations

import numpy as np


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of a greyscale ``image`` (H, W) at ``(x, y)`` px; NaN outside the image."""
    img = np.asarray(image)
    h, w = img.shape[:2]
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    xc = np.clip(x, 0, w - 1.000001)
    yc = np.clip(y, 0, h - 1.000001)
    x0 = xc.astype(np.intp)
    y0 = yc.astype(np.intp)
    a = xc - x0
    b = yc - y0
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
) -> tuple[np.ndarray, np.ndarray]:
    """Locate a dark-to-bright edge along the profile through each of ``points`` (N, 2).

    Each profile runs along ``normals`` (N, 2) (unit, pointing from dark to bright) over
    ``[-half_width, half_width]`` px. The plateaus are the means of the outer quarter of the
    profile on each side; the edge is the crossing of their mid-level nearest the profile centre,
    interpolated linearly between samples and then refined by a straight-line fit of the profile
    within ``regression_half_width`` px of it.

    Returns ``(offsets (N,), ok (N,) bool)``: the signed distance along the normal from each
    point to the edge, and whether the profile had enough contrast and a single clean crossing.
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
    return offsets, ok

