"""Image lines ``l = (a, b, c)`` with ``a u + b v + c = 0``.

Fitted lines are normalised to ``a^2 + b^2 = 1`` so ``l @ (u, v, 1)`` is a signed distance (px).
"""

from __future__ import annotations

import numpy as np

from .._checks import check_shape
from ..errors import DegenerateInputError


def fit_line(points: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Total-least-squares line through ``points`` (N, 2), N >= 2.

    Returns ``l`` (3,) with ``a^2 + b^2 = 1``: the line minimising the sum of squared
    perpendicular distances (optionally weighted).

    >>> l = fit_line(np.array([[0., 1.], [1., 1.], [2., 1.]]))
    >>> np.allclose(np.abs(l), [0, 1, 1])
    True
    """
    check_shape(points, ("N", 2), "points")
    if len(points) < 2:
        raise DegenerateInputError(f"fit_line needs at least 2 points, got {len(points)}")
    w = np.ones(len(points)) if weights is None else np.asarray(weights, float)
    centre = (w[:, None] * points).sum(0) / w.sum()
    d = (points - centre) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    n = vt[-1]
    return np.array([n[0], n[1], -n @ centre])


def line_through(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Homogeneous line through two homogeneous points (3,), ``p x q`` (not normalised)."""
    check_shape(p, (3,), "p")
    check_shape(q, (3,), "q")
    return np.cross(p, q)


def intersect_lines(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    """Homogeneous intersection point of two lines (3,), ``l1 x l2`` (may be at infinity)."""
    check_shape(l1, (3,), "l1")
    check_shape(l2, (3,), "l2")
    return np.cross(l1, l2)


def normalise_line(l: np.ndarray) -> np.ndarray:
    """Scale a line so that ``a^2 + b^2 = 1``."""
    check_shape(l, (3,), "l")
    return np.asarray(l, float) / np.hypot(l[0], l[1])


def point_line_distance(points: np.ndarray, l: np.ndarray) -> np.ndarray:
    """Signed distances (N,) of ``points`` (N, 2) to the line ``l`` (any scale), in pixels."""
    check_shape(points, ("N", 2), "points")
    l = normalise_line(l)
    return points @ l[:2] + l[2]
