"""Conics: fitting, normalisation, intersection with a line, ellipse parameters.

A conic is a symmetric 3x3 matrix ``E`` (book eq. 3.5 layout)::

    E = [[a, d, e],
         [d, b, f],
         [e, f, c]]      m^T E m = a u^2 + b v^2 + c + 2d uv + 2e u + 2f v

Fitted conics are returned with ``||E||_F = 1`` and a sign such that the inside of an ellipse
has ``m^T E m < 0``.
"""

from __future__ import annotations

import numpy as np

from .._checks import check_shape
from ..errors import DegenerateInputError
from .homogeneous import hartley_normalisation


def conic_from_coefficients(a: float, b: float, c: float, d: float, e: float, f: float) -> np.ndarray:
    """Build ``E`` from the book's coefficient vector ``(a, b, c, d, e, f)``."""
    return np.array([[a, d, e], [d, b, f], [e, f, c]], dtype=float)


def normalise_conic(E: np.ndarray) -> np.ndarray:
    """Scale ``E`` to unit Frobenius norm, with the sign making an ellipse's interior negative."""
    E = np.asarray(E, float)
    E = 0.5 * (E + E.T)
    E = E / np.linalg.norm(E)
    if is_ellipse(E) and E[0, 0] + E[1, 1] < 0:
        E = -E
    return E


def is_ellipse(E: np.ndarray) -> bool:
    """True if ``E`` is a real, non-degenerate ellipse (``det`` of the 2x2 block > 0, real points)."""
    E = np.asarray(E, float)
    check_shape(E, (3, 3), "E")
    if E[0, 0] * E[1, 1] - E[0, 1] ** 2 <= 0:
        return False
    # Real ellipse: the centre lies inside, i.e. sign(E(centre)) opposite to sign(a).
    centre = ellipse_centre(E)
    m = np.array([centre[0], centre[1], 1.0])
    return bool(float(m @ E @ m) * E[0, 0] < 0)


def fit_conic(points: np.ndarray, *, normalise: bool = True) -> np.ndarray:
    """Least-squares conic through ``points`` (N, 2), N >= 5 (book eq. 3.5).

    Each point gives the row ``[u^2, v^2, 1, 2uv, 2u, 2v]``; the coefficients are the right
    singular vector of the smallest singular value. With ``normalise`` (default) the points are
    Hartley-normalised first and the conic de-normalised by ``E = T^T E' T``; ``normalise=False``
    is the book's raw version (ill-conditioned for pixel coordinates).

    Returns ``E`` (3, 3) with ``||E||_F = 1``.

    >>> t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    >>> E = fit_conic(np.c_[3 + 2 * np.cos(t), 1 + np.sin(t)])
    >>> np.allclose(ellipse_centre(E), [3, 1])
    True
    """
    check_shape(points, ("N", 2), "points")
    if len(points) < 5:
        raise DegenerateInputError(f"a conic needs at least 5 points, got {len(points)}")
    points = np.asarray(points, float)
    T = hartley_normalisation(points) if normalise else np.eye(3)
    p = points @ T[:2, :2].T + T[:2, 2]
    u, v = p[:, 0], p[:, 1]
    A = np.column_stack([u * u, v * v, np.ones_like(u), 2 * u * v, 2 * u, 2 * v])
    # full only when under-determined (5 points: the null vector is vt[5]); economy otherwise
    _, _, vt = np.linalg.svd(A, full_matrices=len(A) < 6)
    En = conic_from_coefficients(*vt[-1])
    return normalise_conic(T.T @ En @ T)


def fit_ellipse(points: np.ndarray) -> np.ndarray:
    """:func:`fit_conic`, raising :class:`DegenerateInputError` if the fit is not an ellipse."""
    E = fit_conic(points)
    if not is_ellipse(E):
        raise DegenerateInputError("the fitted conic is not an ellipse")
    return E


def ellipse_centre(E: np.ndarray) -> np.ndarray:
    """Centre (2,) of a central conic: the pole of the line at infinity, ``E^-1 (0, 0, 1)``."""
    check_shape(E, (3, 3), "E")
    c = np.linalg.solve(np.asarray(E, float), [0.0, 0.0, 1.0])
    return c[:2] / c[2]


def ellipse_parameters(E: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """Centre (2,), semi-axes ``a >= b`` (px) and the angle (rad) of the major axis to the x axis."""
    E = normalise_conic(E)
    centre = ellipse_centre(E)
    m = np.array([centre[0], centre[1], 1.0])
    k = -(m @ E @ m)
    w, vec = np.linalg.eigh(E[:2, :2])
    axes = np.sqrt(k / w)
    order = np.argsort(-axes)
    major = vec[:, order[0]]
    return centre, float(axes[order[0]]), float(axes[order[1]]), float(np.arctan2(major[1], major[0]))


def conic_from_ellipse(centre: np.ndarray, a: float, b: float, angle: float) -> np.ndarray:
    """Conic matrix of the ellipse with ``centre``, semi-axes ``a, b`` and major-axis ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    A = R @ np.diag([1 / a**2, 1 / b**2]) @ R.T
    x0 = np.asarray(centre, float)
    E = np.zeros((3, 3))
    E[:2, :2] = A
    E[:2, 2] = E[2, :2] = -A @ x0
    E[2, 2] = x0 @ A @ x0 - 1
    return normalise_conic(E)


def sample_ellipse(E: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Points (N, 2) on an ellipse at parametric ``angles`` (rad) measured from its major axis."""
    centre, a, b, phi = ellipse_parameters(E)
    c, s = np.cos(phi), np.sin(phi)
    x, y = a * np.cos(angles), b * np.sin(angles)
    return np.c_[centre[0] + c * x - s * y, centre[1] + s * x + c * y]


def transform_conic(E: np.ndarray, H: np.ndarray) -> np.ndarray:
    """Image of conic ``E`` under the point homography ``H`` (x' = H x): ``H^-T E H^-1``."""
    check_shape(E, (3, 3), "E")
    check_shape(H, (3, 3), "H")
    Hi = np.linalg.inv(H)
    return normalise_conic(Hi.T @ E @ Hi)


def sampson_distance(E: np.ndarray, points: np.ndarray) -> np.ndarray:
    """First-order geometric distance (N,) of ``points`` (N, 2) to the conic ``E``, in pixels."""
    check_shape(E, (3, 3), "E")
    check_shape(points, ("N", 2), "points")
    m = np.c_[points, np.ones(len(points))]
    Em = m @ E
    alg = np.einsum("ij,ij->i", Em, m)
    grad = 2 * Em[:, :2]
    return alg / np.linalg.norm(grad, axis=1)


def intersect_line_conic(l: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The two intersections of line ``l`` and conic ``E`` (spec 0.2).

    With ``p, q`` an orthonormal basis of the null space of ``l^T``, points are ``m = p + tau q``
    and ``(q^T E q) tau^2 + 2 (p^T E q) tau + p^T E p = 0``.

    Returns ``(m1, m2, disc)``: two complex homogeneous points (3,), each scaled to unit complex
    norm, and the discriminant of the quadratic normalised to be scale-free. ``disc < 0`` means a
    complex-conjugate pair (``m2 = conj(m1)``), as for a vanishing line and the image of a circle.
    """
    check_shape(l, (3,), "l")
    check_shape(E, (3, 3), "E")
    l = np.asarray(l, float)
    E = np.asarray(E, float)
    _, _, vt = np.linalg.svd(l.reshape(1, 3))
    p0, q0 = vt[1], vt[2]
    # Any orthonormal basis of the line works; pick the one whose leading coefficient is largest,
    # so a basis point that happens to lie on the conic does not make the quadratic degenerate.
    bases = [(p0, q0), (q0, p0), ((p0 + q0) / np.sqrt(2), (p0 - q0) / np.sqrt(2))]
    p, q = max(bases, key=lambda b: abs(b[1] @ E @ b[1]))
    A, B, C = q @ E @ q, p @ E @ q, p @ E @ p
    scale = abs(A) + abs(B) + abs(C)
    if scale == 0 or abs(A) < 1e-14 * scale:
        raise DegenerateInputError("the line lies on the conic (degenerate conic)")
    disc = (B * B - A * C) / (abs(B * B) + abs(A * C) + 1e-300)
    root = np.sqrt(complex(B * B - A * C))
    taus = ((-B + root) / A, (-B - root) / A)
    out = []
    for tau in taus:
        m = p.astype(complex) + tau * q
        out.append(m / np.linalg.norm(m))
    return out[0], out[1], float(disc)
