"""The image of the absolute conic (IAC) ``Theta = K^-T K^-1``: constraint rows, solve, K.

The unknown vector is ``theta = (t11, t12, t22, t13, t23, t33)`` (spec 0.3), so that for any
3-vectors ``a, b``: ``a^T Theta b = v(a, b) @ theta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._checks import check_shape
from ..errors import DegenerateInputError


def v_row(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row ``v(a, b)`` (6,) with ``a^T Theta b = v(a, b) @ theta``. Works for complex input."""
    check_shape(a, (3,), "a")
    check_shape(b, (3,), "b")
    return np.array(
        [
            a[0] * b[0],
            a[0] * b[1] + a[1] * b[0],
            a[1] * b[1],
            a[2] * b[0] + a[0] * b[2],
            a[2] * b[1] + a[1] * b[2],
            a[2] * b[2],
        ]
    )


def circular_point_rows(m_J: np.ndarray) -> np.ndarray:
    """The two real rows (2, 6) of ``m_J^T Theta m_J = 0`` for an imaged circular point (3,) complex.

    ``m_J = x + j y`` (scaled to unit complex norm here) gives ``Re: v(x,x) - v(y,y)`` and
    ``Im: v(x,y)`` (plain transpose, not the conjugate transpose). Each row is scaled to unit norm.
    """
    check_shape(m_J, (3,), "m_J")
    m = np.asarray(m_J, complex)
    m = m / np.linalg.norm(m)
    x, y = m.real, m.imag
    rows = np.vstack([v_row(x, x) - v_row(y, y), v_row(x, y)])
    return rows / np.linalg.norm(rows, axis=1, keepdims=True)


def theta_to_matrix(theta: np.ndarray) -> np.ndarray:
    """Symmetric 3x3 ``Theta`` from the 6-vector ``theta``."""
    check_shape(theta, (6,), "theta")
    t11, t12, t22, t13, t23, t33 = theta
    return np.array([[t11, t12, t13], [t12, t22, t23], [t13, t23, t33]])


def iac_from_K(K: np.ndarray) -> np.ndarray:
    """``Theta = K^-T K^-1`` scaled to unit Frobenius norm."""
    check_shape(K, (3, 3), "K")
    Ki = np.linalg.inv(K)
    Theta = Ki.T @ Ki
    return Theta / np.linalg.norm(Theta)


@dataclass(frozen=True)
class IACSolution:
    """Result of :func:`solve_iac`.

    Attributes
    ----------
    Theta: (3, 3) the IAC, unit Frobenius norm, positive definite.
    singular_values: of the (reduced, column-scaled) stacked system, descending, padded with
        zeros to the number of unknowns.
    gap: ``s[-2] / s[0]``. The smallest singular value belongs to the solution; the one before it
        must stay clear of zero, so a small gap means a near-degenerate set of views.
    """

    Theta: np.ndarray
    singular_values: np.ndarray
    gap: float


def solve_iac(rows: np.ndarray, *, zero_skew: bool = False, square_pixels: bool = False,
              centred: bool = False) -> IACSolution:
    """Solve ``A theta = 0`` for the IAC by SVD (book 3.2.5 step 5).

    Parameters
    ----------
    rows: (M, 6) stacked constraint rows (``circular_point_rows`` or orthogonality rows).
    zero_skew: impose ``s = 0``, i.e. ``t12 = 0`` (drops that column; 4 unknowns).
    square_pixels: impose ``s = 0`` and ``fx = fy``, i.e. ``t12 = 0, t11 = t22`` (3 unknowns).
    centred: the image coordinates are centred on the (known) principal point and ``s = 0``, so
        ``Theta = diag(1/fu^2, 1/fv^2, 1)`` up to scale (book model 2.2; 2 degrees of freedom,
        one view suffices).

    Raises :class:`DegenerateInputError` when there are fewer independent rows than unknowns
    or the solution is not positive definite.
    """
    check_shape(rows, ("M", 6), "rows")
    A = np.asarray(rows, float)
    if centred:
        B = A[:, [0, 2, 5]]
        expand = np.zeros((6, 3))
        expand[0, 0] = expand[2, 1] = expand[5, 2] = 1.0
    elif square_pixels:
        B = np.column_stack([A[:, 0] + A[:, 2], A[:, 3], A[:, 4], A[:, 5]])
        expand = np.array(
            [[1, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float
        )
    elif zero_skew:
        B = A[:, [0, 2, 3, 4, 5]]
        expand = np.zeros((6, 5))
        for j, i in enumerate([0, 2, 3, 4, 5]):
            expand[i, j] = 1.0
    else:
        B = A
        expand = np.eye(6)
    n_unknown = B.shape[1]
    if len(B) < n_unknown - 1:
        raise DegenerateInputError(
            f"{len(B)} constraints for {n_unknown - 1} degrees of freedom of the IAC",
            advice="take more views of the pattern",
        )
    # Column scaling improves conditioning; undo it afterwards.
    scale = np.linalg.norm(B, axis=0)
    scale[scale == 0] = 1.0
    _, s, vt = np.linalg.svd(B / scale, full_matrices=len(B) < B.shape[1])
    s = np.concatenate([s, np.zeros(n_unknown - len(s))])  # fewer rows than unknowns
    theta = expand @ (vt[-1] / scale)
    gap = float(s[-2] / s[0])
    Theta = theta_to_matrix(theta)
    if np.trace(Theta) < 0:
        Theta = -Theta
    Theta = Theta / np.linalg.norm(Theta)
    if gap < 1e-9:
        raise DegenerateInputError(
            f"the views do not determine the image of the absolute conic (singular-value gap {gap:.1e})",
            advice="tilt the pattern more (20-60 degrees) and about different axes in each view",
        )
    if np.min(np.linalg.eigvalsh(Theta)) <= 0:
        raise DegenerateInputError(
            "the image of the absolute conic is not positive definite",
            advice="the views are too noisy or too close to fronto-parallel; retake with more tilt",
        )
    return IACSolution(Theta=Theta, singular_values=s, gap=gap)


def K_from_iac(Theta: np.ndarray) -> np.ndarray:
    """Camera matrix from the IAC by Cholesky (book 3.2.5 step 6).

    ``Theta = L L^T`` (lower ``L``), ``U = L^T = K^-1`` up to scale, ``K = U^-1 / (U^-1)[2, 2]``.
    Raises :class:`DegenerateInputError` if ``Theta`` is not positive definite.
    """
    check_shape(Theta, (3, 3), "Theta")
    Theta = np.asarray(Theta, float)
    if Theta[0, 0] < 0:
        Theta = -Theta
    try:
        L = np.linalg.cholesky(Theta)
    except np.linalg.LinAlgError as exc:
        raise DegenerateInputError(
            "the image of the absolute conic is not positive definite",
            advice="retake views with more tilt; check that the pattern is detected correctly",
        ) from exc
    K = np.linalg.inv(L.T)
    return K / K[2, 2]


def K_from_iac_closed_form(Theta: np.ndarray) -> np.ndarray:
    """Zhang's closed-form extraction (spec 0.4) - a cross-check of :func:`K_from_iac`."""
    check_shape(Theta, (3, 3), "Theta")
    B = np.asarray(Theta, float)
    if B[0, 0] < 0:
        B = -B
    B11, B12, B22, B13, B23, B33 = B[0, 0], B[0, 1], B[1, 1], B[0, 2], B[1, 2], B[2, 2]
    v0 = (B12 * B13 - B11 * B23) / (B11 * B22 - B12**2)
    lam = B33 - (B13**2 + v0 * (B12 * B13 - B11 * B23)) / B11
    fu = np.sqrt(lam / B11)
    fv = np.sqrt(lam * B11 / (B11 * B22 - B12**2))
    s = -B12 * fu**2 * fv / lam
    u0 = s * v0 / fv - B13 * fu**2 / lam
    return np.array([[fu, s, u0], [0, fv, v0], [0, 0, 1.0]])
