"""Homogeneous coordinates and Hartley normalisation.

Points are rows: Euclidean ``(N, 2)``, homogeneous ``(N, 3)``.
"""

from __future__ import annotations

import numpy as np

from .._checks import check_shape


def to_homogeneous(points: np.ndarray) -> np.ndarray:
    """Append a column of ones: ``(N, d) -> (N, d+1)``."""
    points = np.asarray(points, dtype=float)
    return np.concatenate([points, np.ones((*points.shape[:-1], 1))], axis=-1)


def from_homogeneous(points: np.ndarray) -> np.ndarray:
    """Divide by the last coordinate: ``(N, d+1) -> (N, d)``. Points at infinity give inf."""
    points = np.asarray(points)
    return points[..., :-1] / points[..., -1:]


def hartley_normalisation(points: np.ndarray) -> np.ndarray:
    """Similarity ``T`` (3x3) moving ``points`` (N, 2) to zero mean and mean distance sqrt(2).

    >>> T = hartley_normalisation(np.array([[0., 0.], [2., 0.], [0., 2.], [2., 2.]]))
    >>> np.allclose(T @ [1, 1, 1], [0, 0, 1])
    True
    """
    check_shape(points, ("N", 2), "points")
    mean = points.mean(axis=0)
    dist = np.linalg.norm(points - mean, axis=1).mean()
    s = np.sqrt(2.0) / dist if dist > 0 else 1.0
    return np.array([[s, 0.0, -s * mean[0]], [0.0, s, -s * mean[1]], [0.0, 0.0, 1.0]])


def unit(v: np.ndarray, axis: int = -1) -> np.ndarray:
    """Scale ``v`` to unit Euclidean norm along ``axis`` (complex vectors use the modulus)."""
    v = np.asarray(v)
    return v / np.linalg.norm(v, axis=axis, keepdims=True)
