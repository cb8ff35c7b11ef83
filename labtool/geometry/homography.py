"""Plane-to-image homographies: normalised DLT and application."""

from __future__ import annotations

import numpy as np

from .._checks import check_shape
from ..errors import DegenerateInputError
from .homogeneous import hartley_normalisation


def homography_dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``H_dst_src`` (3, 3) from N >= 4 correspondences ``src, dst`` (N, 2), normalised DLT.

    Both point sets are Hartley-normalised, the 2N x 9 system is solved by SVD and the result is
    de-normalised and scaled so that ``H[2, 2] = 1`` (or unit norm if that entry vanishes).

    >>> src = np.array([[0., 0], [1, 0], [1, 1], [0, 1]])
    >>> H = homography_dlt(src, 2 * src + 3)
    >>> np.allclose(H, [[2, 0, 3], [0, 2, 3], [0, 0, 1]])
    True
    """
    n = check_shape(src, ("N", 2), "src")["N"]
    check_shape(dst, (n, 2), "dst")
    if n < 4:
        raise DegenerateInputError(f"a homography needs 4 correspondences, got {n}")
    Ts, Td = hartley_normalisation(src), hartley_normalisation(dst)
    s = src @ Ts[:2, :2].T + Ts[:2, 2]
    d = dst @ Td[:2, :2].T + Td[:2, 2]
    A = np.zeros((2 * n, 9))
    A[0::2, 0:2] = s
    A[0::2, 2] = 1
    A[0::2, 6:8] = -d[:, :1] * s
    A[0::2, 8] = -d[:, 0]
    A[1::2, 3:5] = s
    A[1::2, 5] = 1
    A[1::2, 6:8] = -d[:, 1:] * s
    A[1::2, 8] = -d[:, 1]
    _, sv, vt = np.linalg.svd(A, full_matrices=len(A) < 9)  # full only for 4 points
    sv = np.concatenate([sv, np.zeros(9 - len(sv))])  # 4 points: 8 rows for 9 unknowns
    if sv[-2] < 1e-9 * sv[0]:
        raise DegenerateInputError("the correspondences are degenerate (collinear points?)")
    Hn = vt[-1].reshape(3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    return H / H[2, 2] if abs(H[2, 2]) > 1e-12 * np.linalg.norm(H) else H / np.linalg.norm(H)


def apply_homography(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map Euclidean ``points`` (N, 2) by ``H`` (3, 3); returns (N, 2)."""
    check_shape(points, ("N", 2), "points")
    check_shape(H, (3, 3), "H")
    p = points @ H[:, :2].T + H[:, 2]
    return p[:, :2] / p[:, 2:]
