"""Pure functions behind the run screen's judgements (no Textual import): the apparent pose of a
detected polygon, whether the pattern is steady, whether a pose is new, the coverage grid, and
the residual field of a calibration.

The apparent pose of a view comes from the ellipse through the polygon's vertices: a circle
tilted by ``theta`` about an in-plane axis images (nearly) as an ellipse with axis ratio
``cos(theta)``, its major axis along the tilt axis. That is enough to tell poses apart and to
say "tilted about 35 degrees" before any calibration exists.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ApparentPose:
    """Where a detected polygon lies: centroid ``(x, y)`` px, apparent ``tilt_deg`` (0 = facing
    the camera), the image direction of the tilt axis ``axis_deg`` in [0, 180), and the mean
    radius ``size_px``."""

    cx: float
    cy: float
    tilt_deg: float
    axis_deg: float
    size_px: float


def apparent_pose(vertices: np.ndarray) -> ApparentPose:
    """The :class:`ApparentPose` of polygon ``vertices`` (N, 2) px. With fewer than 5 points, or
    points no ellipse fits, the tilt is unknown and reported as 0 (never raises)."""
    import cv2

    v = np.asarray(vertices, np.float32).reshape(-1, 2)
    if len(v) == 0:
        return ApparentPose(0.0, 0.0, 0.0, 0.0, 0.0)
    c = v.mean(axis=0)
    size = float(np.linalg.norm(v - c, axis=1).mean())
    try:
        (_, _), (d1, d2), angle = cv2.fitEllipse(v) if len(v) >= 5 else ((0, 0), (1.0, 1.0), 0.0)
    except cv2.error:
        d1 = d2 = 1.0
        angle = 0.0
    if not (np.isfinite(d1) and np.isfinite(d2)) or min(d1, d2) < 0:
        d1 = d2 = 1.0
    major, minor = max(d1, d2), min(d1, d2)
    ratio = min(1.0, minor / major) if major > 0 else 1.0
    axis = angle if d1 >= d2 else angle + 90.0  # OpenCV's angle is that of the first axis
    return ApparentPose(float(c[0]), float(c[1]), math.degrees(math.acos(ratio)), axis % 180.0, size)


def is_steady(history: Sequence[np.ndarray], tolerance_px: float = 1.0, frames: int = 3) -> bool:
    """True when the last ``frames`` detections (each (N, 2) px) differ by less than
    ``tolerance_px`` at every vertex: the pattern is held still."""
    if len(history) < frames:
        return False
    last = [np.asarray(h, float) for h in history[-frames:]]
    if any(h.shape != last[0].shape for h in last):
        return False
    return all(np.abs(h - last[-1]).max() < tolerance_px for h in last[:-1])


def is_new_pose(
    pose: ApparentPose,
    seen: Sequence[ApparentPose],
    image_size: tuple[int, int],
    *,
    min_shift: float = 0.08,
    min_tilt_deg: float = 8.0,
    min_axis_deg: float = 25.0,
) -> bool:
    """True when ``pose`` differs from every pose in ``seen``: moved by more than ``min_shift``
    of the image diagonal, or tilted ``min_tilt_deg`` more or less, or (for tilted views) about
    an axis ``min_axis_deg`` away."""
    diag = math.hypot(*image_size)
    for s in seen:
        shift = math.hypot(pose.cx - s.cx, pose.cy - s.cy) / diag
        dtilt = abs(pose.tilt_deg - s.tilt_deg)
        daxis = abs((pose.axis_deg - s.axis_deg + 90.0) % 180.0 - 90.0)
        turned = min(pose.tilt_deg, s.tilt_deg) > 10.0 and daxis > min_axis_deg
        if shift <= min_shift and dtilt <= min_tilt_deg and not turned:
            return False
    return True


def coverage_grid(
    polygons: Sequence[np.ndarray], image_size: tuple[int, int], cols: int, rows: int
) -> np.ndarray:
    """(rows, cols) counts: in how many of ``polygons`` (each (N, 2) px; their convex hulls)
    each cell's centre lies."""
    import cv2

    w, h = image_size
    grid = np.zeros((rows, cols), int)
    if cols <= 0 or rows <= 0:
        return grid
    xs = (np.arange(cols) + 0.5) * w / cols
    ys = (np.arange(rows) + 0.5) * h / rows
    for poly in polygons:
        p = np.asarray(poly, np.float32).reshape(-1, 1, 2)
        if len(p) < 3:
            continue
        p = cv2.convexHull(p)
        for r, y in enumerate(ys):
            for c, x in enumerate(xs):
                if cv2.pointPolygonTest(p, (float(x), float(y)), False) >= 0:
                    grid[r, c] += 1
    return grid


def tilt_histogram(tilts_deg: Sequence[float], edges: Sequence[float] = (0, 20, 40, 60, 90)) -> list[int]:
    """Counts of ``tilts_deg`` in the bins ``edges`` (the last bin includes its right edge)."""
    counts = [0] * (len(edges) - 1)
    for t in tilts_deg:
        for i in range(len(counts)):
            if edges[i] <= t < edges[i + 1] or (i == len(counts) - 1 and t == edges[-1]):
                counts[i] += 1
                break
    return counts


def residual_field(
    positions: np.ndarray, residuals: np.ndarray, image_size: tuple[int, int], cols: int, rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Mean residual vector per image cell: ``(mean (rows, cols, 2) px, count (rows, cols))``.

    ``positions`` (M, 2) px are where residuals (M, 2) px were measured (observed vertices).
    """
    w, h = image_size
    mean = np.zeros((rows, cols, 2))
    count = np.zeros((rows, cols), int)
    pos = np.asarray(positions, float).reshape(-1, 2)
    res = np.asarray(residuals, float).reshape(-1, 2)
    if cols <= 0 or rows <= 0 or len(pos) == 0:
        return mean, count
    c = np.clip((pos[:, 0] / w * cols).astype(int), 0, cols - 1)
    r = np.clip((pos[:, 1] / h * rows).astype(int), 0, rows - 1)
    np.add.at(mean, (r, c), res)
    np.add.at(count, (r, c), 1)
    nz = count > 0
    mean[nz] /= count[nz][:, None]
    return mean, count


ARROWS = "→↘↓↙←↖↑↗"
"""Arrows for the eight directions, starting at +x and turning towards +y (image y is down)."""


def arrow(dx: float, dy: float) -> str:
    """The arrow nearest to the image direction ``(dx, dy)`` (y down)."""
    k = round(math.atan2(dy, dx) / (math.pi / 4)) % 8
    return ARROWS[k]
