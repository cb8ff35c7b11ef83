"""Vanishing points and vanishing lines (book 3.2.2)."""

from __future__ import annotations

import numpy as np

from .._checks import check_shape
from ..errors import DegenerateInputError


def vanishing_point(l1: np.ndarray, l2: np.ndarray) -> np.ndarray:
    """Vanishing point (3,) of two imaged parallel lines, ``l1 x l2``, scaled to unit norm."""
    check_shape(l1, (3,), "l1")
    check_shape(l2, (3,), "l2")
    l1, l2 = np.asarray(l1, float), np.asarray(l2, float)
    q = np.cross(l1, l2)
    n = np.linalg.norm(q)
    if n <= 1e-12 * np.linalg.norm(l1) * np.linalg.norm(l2):
        raise DegenerateInputError("the two lines coincide: no vanishing point")
    return q / n


def vanishing_line(points: np.ndarray) -> np.ndarray:
    """Least-squares line (3,) through homogeneous vanishing points ``points`` (N, 3), N >= 2.

    Each point is scaled to unit norm, the points are stacked, and the line is the last right
    singular vector (spec 2.3 step 3). The result has unit norm and is defined up to sign.
    """
    check_shape(points, ("N", 3), "points")
    if len(points) < 2:
        raise DegenerateInputError(f"a vanishing line needs 2 vanishing points, got {len(points)}")
    P = np.asarray(points, float)
    P = P / np.linalg.norm(P, axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(P)
    return vt[-1]
