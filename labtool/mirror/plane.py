"""The mirror plane from the rim ellipses: closed form, disambiguation and refinement.

Camera frame: x right, y down, z forward, mm. All image quantities are *undistorted* pinhole
pixels of ``K``. The mirror plane is ``n . X = d`` with the unit normal ``n`` pointing away from
the camera and ``d = n . C > 0``, ``C`` the rim centre (spec display-mirror-calibration §3).

- :func:`circle_pose_candidates`: the two-fold closed form from one rim ellipse (spec §5.2,
  paper Eqs. 3-22).
- :func:`disambiguate`: the orthogonal-line test with the decisiveness checks (§5.3, Eqs. 23-33).
- :func:`refine_plane`: joint fit of both rims (§5.4, Eqs. 34-37).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import check_shape
from ..geometry.conics import (
    conic_from_coefficients,
    fit_conic,
    is_ellipse,
    normalise_conic,
    sampson_distance,
)
from ..geometry.homogeneous import hartley_normalisation
from .errors import AmbiguityUnresolved, BadLines, LinesNotOrthogonal, NotAnEllipse, RefinementFailed

TAU_ORTH = 0.02
TAU_SEP = 0.05


@dataclass(frozen=True)
class PlaneCandidate:
    """A mirror plane: unit normal ``n`` (3,) away from the camera, centre ``C`` (3,) mm and
    ``d = n . C`` (mm)."""

    n: np.ndarray
    C: np.ndarray
    d: float


def fit_rim_conic(points: np.ndarray) -> np.ndarray:
    """Normalised algebraic conic fit (3, 3), ``||E||_F = 1``, of rim points (N, 2) px, N >= 5.

    The method of :func:`labtool.geometry.fit_conic` with an economy SVD (O(N) memory for the
    hundreds of edge points of a rim).
    """
    pts = np.asarray(points, float)
    if len(pts) < 6:
        return fit_conic(pts)
    T = hartley_normalisation(pts)
    p = pts @ T[:2, :2].T + T[:2, 2]
    u, v = p[:, 0], p[:, 1]
    A = np.column_stack([u * u, v * v, np.ones_like(u), 2 * u * v, 2 * u, 2 * v])
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    return normalise_conic(T.T @ conic_from_coefficients(*vt[-1]) @ T)


def circle_pose_candidates(E: np.ndarray, K: np.ndarray, radius: float) -> list[PlaneCandidate]:
    """Both planes (and centres) of a circle of ``radius`` mm whose image is the conic ``E``.

    Parameters
    ----------
    E : (3, 3) conic of the rim ellipse in undistorted pixels (any scale and sign).
    K : (3, 3) pinhole intrinsics.
    radius : the rim radius, mm.

    Returns
    -------
    Two :class:`PlaneCandidate` (one when the view is frontal, ``lambda1 = lambda2``), each with
    ``||n|| = 1``, ``n . C = d > 0`` and ``C_z > 0``.

    Raises
    ------
    NotAnEllipse
        If ``E`` is not a real ellipse or the cone ``K^T E K`` does not have signature (2, 1).
    """
    check_shape(E, (3, 3), "E")
    check_shape(K, (3, 3), "K")
    E = np.asarray(E, float)
    if not np.all(np.isfinite(E)) or not is_ellipse(normalise_conic(E)):
        raise NotAnEllipse(
            "the rim conic is not a real ellipse", advice="check the rim detection on the black frame"
        )
    Q = K.T @ E @ K
    Q = 0.5 * (Q + Q.T)
    Q /= np.linalg.norm(Q)
    lam, V = np.linalg.eigh(Q)
    if np.sum(lam > 0) == 1:
        Q, lam = -Q, -lam[::-1]
        V = V[:, ::-1]
    else:
        lam, V = lam[::-1], V[:, ::-1]  # descending
    l1, l2, l3 = lam
    if not (l1 >= l2 > 0 > l3):
        raise NotAnEllipse(
            f"the viewing cone of the rim has signature {np.sign(lam).astype(int).tolist()}, not (+, +, -)",
            advice="check the camera intrinsics and the rim detection",
        )
    v1, v3 = V[:, 0], V[:, 2]
    h = np.sqrt(max(l1 - l2, 0.0) / (l1 - l3))
    j = np.sqrt((l2 - l3) / (l1 - l3))
    d = radius * l2 / np.sqrt(-l1 * l3)
    out: list[PlaneCandidate] = []
    for s in (1.0, -1.0):
        n = s * h * v1 - j * v3
        C = (d / l2) * (s * l3 * h * v1 - l1 * j * v3)
        if C[2] < 0:
            n, C = -n, -C
        if out and np.linalg.norm(n - out[0].n) < 1e-12:
            break  # frontal view: the candidates coincide
        out.append(PlaneCandidate(n, C, float(n @ C)))
    return out


def circle_image_conic(K: np.ndarray, n: np.ndarray, C: np.ndarray, radius: float) -> np.ndarray:
    """Image conic (3, 3), ``||E||_F = 1``, of the circle with centre ``C``, normal ``n`` and
    ``radius`` (camera frame, mm): ``E ~ K^-T Q K^-1`` with the cone
    ``Q = d^2 I - d (C n^T + n C^T) + (|C|^2 - r^2) n n^T``, ``d = n . C``."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    C = np.asarray(C, float)
    d = n @ C
    Q = d * d * np.eye(3) - d * (np.outer(C, n) + np.outer(n, C)) + (C @ C - radius**2) * np.outer(n, n)
    Ki = np.linalg.inv(K)
    E = Ki.T @ Q @ Ki
    E = E / np.linalg.norm(E)
    return -E if E[0, 0] + E[1, 1] < 0 else E  # interior negative (real ellipses)


def line_directions(K: np.ndarray, lines: np.ndarray, n: np.ndarray) -> np.ndarray:
    """3D directions (L, 3), not normalised, of image ``lines`` (L, 3) on a plane with normal ``n``:
    ``m_k = (K^T l_k) x n`` (paper Eqs. 27-31)."""
    N = np.asarray(lines, float) @ K  # rows: (K^T l)^T
    return np.cross(N, np.asarray(n, float))


def kappa_matrix(K: np.ndarray, lines: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(L, L) ``|cos|`` of the 3D angles between the image ``lines`` (L, 3) on a plane of normal
    ``n`` (Eq. 32), 0 for orthogonal lines; the diagonal is set to 1."""
    m = line_directions(K, lines, n)
    m = m / np.linalg.norm(m, axis=1, keepdims=True)
    c = np.abs(m @ m.T)
    np.fill_diagonal(c, 1.0)
    return c


def orthogonality(
    K: np.ndarray, lines: np.ndarray, n: np.ndarray, pairs: list[tuple[int, int]] | None = None
) -> float:
    """The orthogonality measure kappa (Eqs. 32-33) of the lines under the plane normal ``n``.

    For two lines it is the paper's ``|cos|`` of their 3D angle; for declared orthogonal
    ``pairs`` the RMS of it over the pairs (spec §5.3: the sum of squares, taken as an RMS so that
    the thresholds keep their meaning); for more lines without pairs, the RMS over each line's
    most nearly orthogonal partner.
    """
    c = kappa_matrix(K, lines, n)
    if pairs is None:
        if len(c) == 2:
            return float(c[0, 1])
        return float(np.sqrt(np.mean(np.min(c, axis=1) ** 2)))
    return float(np.sqrt(np.mean([c[i, j] ** 2 for i, j in pairs])))


@dataclass(frozen=True)
class Disambiguation:
    """Outcome of :func:`disambiguate`: the chosen candidate's ``index``, the ``kappas`` of all
    candidates (same order as given) and the orthogonal ``pairs`` they were measured on."""

    index: int
    kappas: tuple[float, ...]
    pairs: tuple[tuple[int, int], ...] = ()


def disambiguate(
    K: np.ndarray,
    candidates: list[PlaneCandidate],
    lines: np.ndarray,
    pairs: list[tuple[int, int]] | None = None,
    *,
    tau_orth: float = TAU_ORTH,
    tau_sep: float = TAU_SEP,
) -> Disambiguation:
    """Choose the candidate under which the image ``lines`` (L, 3) are orthogonal in 3D.

    The lines lie on a plane parallel to the mirror (printed on the board under it). Two lines,
    or declared ``pairs``: the spec's test on kappa (§5.3). More lines without ``pairs`` (a square
    with its diagonals, found automatically): a pair is orthogonal under a candidate if its kappa
    is below ``tau_orth``; the candidate with more orthogonal pairs wins, and it is ambiguous if the
    other one has as many pairs below ``tau_sep``. With two lines both rules are the same.

    Raises
    ------
    BadLines
        Fewer than two lines, two lines to be compared that are parallel in the image, or a line
        whose plane of sight is parallel to the mirror plane.
    LinesNotOrthogonal
        No candidate makes the lines orthogonal (the best kappa exceeds ``tau_orth``).
    AmbiguityUnresolved
        The other candidate also makes them orthogonal to ``tau_sep`` (the blind orientation).
    """
    lines = np.asarray(lines, float)
    if lines.ndim != 2 or lines.shape[1] != 3 or len(lines) < 2:
        raise BadLines(
            "the mirror-plane test needs at least two image lines", advice="print two orthogonal lines"
        )
    ln = lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)
    sin_img = np.abs(ln[:, None, 0] * ln[None, :, 1] - ln[:, None, 1] * ln[None, :, 0])
    checked = pairs if pairs is not None else [(0, 1)] if len(ln) == 2 else []
    for i, k in checked:
        if sin_img[i, k] < np.sin(np.radians(3.0)):
            raise BadLines(
                f"lines {i} and {k} are parallel in the image",
                advice="use two lines that cross at a clear angle in the image",
            )
    N = ln @ K
    for cand in candidates:
        sin_ = np.linalg.norm(np.cross(N, cand.n), axis=1) / np.linalg.norm(N, axis=1)
        if np.any(sin_ < 1e-3):
            raise BadLines(
                "a line's plane of sight is parallel to the mirror plane",
                advice="move the lines on the board so that they are not seen edge-on",
            )
    if pairs is not None or len(ln) == 2:
        use = list(pairs) if pairs is not None else [(0, 1)]
        kappas = tuple(orthogonality(K, ln, c.n, use) for c in candidates)
        best = int(np.argmin(kappas))
        ambiguous = len(candidates) > 1 and kappas[1 - best] < tau_sep
    else:
        mats = [kappa_matrix(K, ln, c.n) for c in candidates]
        iu = np.triu_indices(len(ln), 1)
        n_orth = [int(np.sum(c[iu] < tau_orth)) for c in mats]
        best = int(np.argmax(n_orth))
        use = [(int(i), int(k)) for i, k in zip(*iu, strict=True) if mats[best][i, k] < tau_orth]
        if not use:
            use = [(0, 1)]
        kappas = tuple(float(np.sqrt(np.mean([c[i, k] ** 2 for i, k in use]))) for c in mats)
        ambiguous = len(candidates) > 1 and int(np.sum(mats[1 - best][iu] < tau_sep)) >= n_orth[best]
    if kappas[best] > tau_orth:
        raise LinesNotOrthogonal(
            f"the board lines are not orthogonal under either mirror plane (kappa {kappas[best]:.3f} > "
            f"{tau_orth})",
            advice="print two orthogonal lines on a plane parallel to the mirror (the board under it)",
        )
    if ambiguous:
        raise AmbiguityUnresolved(
            f"both mirror planes make the lines orthogonal (kappa {kappas[best]:.3f} and "
            f"{kappas[1 - best]:.3f}, threshold {tau_sep})",
            advice="rotate the line pair about 45 degrees on the board, or add a square with diagonals",
        )
    return Disambiguation(best, kappas, tuple(use))


@dataclass
class RefinedPlane:
    """Result of :func:`refine_plane`: ``n``, ``C``, ``d`` as in :class:`PlaneCandidate`,
    ``rms_px`` the residual RMS (px), ``cov`` (6, 6) the first-order covariance of ``(n, C)``
    (unitless, mm; the ``n`` block lies in the tangent plane) from the residual scale
    ``sigma_px``; zero when not refined."""

    n: np.ndarray
    C: np.ndarray
    d: float
    rms_px: float
    cov: np.ndarray = field(default_factory=lambda: np.zeros((6, 6)))
    sigma_px: float = 0.0


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(n, a)
    a /= np.linalg.norm(a)
    return a, np.cross(n, a)


def _circle_points(n: np.ndarray, C: np.ndarray, radius: float, m: int = 360) -> np.ndarray:
    """Eq. 36 (reconstructed): X(theta) = C + r (cos theta a + sin theta b), (m, 3)."""
    a, b = _tangent_basis(n)
    th = 2 * np.pi * np.arange(m) / m
    return C + radius * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)


def refine_plane(
    K: np.ndarray,
    start: PlaneCandidate,
    radii: tuple[float, float],
    *,
    outer_points: np.ndarray | None = None,
    inner_points: np.ndarray | None = None,
    E_outer: np.ndarray | None = None,
    E_inner: np.ndarray | None = None,
    mode: str | None = "both",
) -> RefinedPlane:
    """Refine the mirror plane on the rims by Levenberg-Marquardt (Eq. 37).

    Parameters: ``n`` (2 DOF, tangent step about the start) and ``C`` (3 DOF). Two residuals:

    - with edge points (``outer_points``, ``inner_points``: (M, 2) undistorted px): the Sampson
      distance of every measured edge point to the image of the model circle, i.e. a geometric
      fit of the rims themselves (first-order maximum likelihood for Gaussian edge noise);
    - with conics only (``E_outer``, ``E_inner``): the spec's residual, the Sampson distance of
      360 projected model-circle points to the fitted conic (§5.4).

    ``mode`` is ``"both"`` (default: outer and inner rim), ``"inner"`` (the paper's wording) or
    ``None`` (keep ``start``). Raises :class:`RefinementFailed` if the residual RMS exceeds 2 px
    or the normal moves by more than 10 degrees.
    """
    from scipy.optimize import least_squares

    R_out, r_in = radii
    if mode is None:
        return RefinedPlane(start.n.copy(), start.C.copy(), float(start.d), 0.0)
    use_points = inner_points is not None
    rims: list[tuple[float, np.ndarray]] = []
    if use_points:
        if mode == "both" and outer_points is not None:
            rims.append((R_out, np.asarray(outer_points, float)))
        rims.append((r_in, np.asarray(inner_points, float)))
    else:
        if E_inner is None:
            raise ValueError("refine_plane needs inner_points or E_inner")
        if mode == "both" and E_outer is not None:
            rims.append((R_out, np.asarray(E_outer, float)))
        rims.append((r_in, np.asarray(E_inner, float)))
    n0 = start.n / np.linalg.norm(start.n)
    a0, b0 = _tangent_basis(n0)

    def unpack(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = n0 + p[0] * a0 + p[1] * b0
        return n / np.linalg.norm(n), start.C + p[2:5]

    def residuals(p: np.ndarray) -> np.ndarray:
        n, C = unpack(p)
        out = []
        for r, data in rims:
            if use_points:
                out.append(sampson_distance(circle_image_conic(K, n, C, r), data))
            else:
                X = _circle_points(n, C, r)
                x = X @ K.T
                out.append(sampson_distance(data, x[:, :2] / x[:, 2:]))
        return np.concatenate(out)

    res = least_squares(
        residuals, np.zeros(5), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000
    )
    n, C = unpack(res.x)
    m = len(res.fun)
    rms = float(np.sqrt(np.mean(res.fun**2)))
    moved = np.degrees(np.arccos(np.clip(n @ n0, -1, 1)))
    if not np.isfinite(rms) or rms > 2.0 or moved > 10.0:
        raise RefinementFailed(
            f"the rim refinement diverged (residual {rms:.2f} px, normal moved {moved:.1f} deg)",
            advice="check that both rims are detected cleanly and the radii are right",
        )
    sigma2 = float(res.fun @ res.fun) / max(m - 5, 1)
    try:
        cov_p = sigma2 * np.linalg.inv(res.jac.T @ res.jac)
    except np.linalg.LinAlgError:
        cov_p = np.full((5, 5), np.nan)
    # n = normalize(n0 + p0 a0 + p1 b0): at the optimum dn/dp ~ (I - n n^T)[a0 b0] / |.|
    nn = n0 + res.x[0] * a0 + res.x[1] * b0
    J = np.zeros((6, 5))
    J[:3, :2] = (np.eye(3) - np.outer(n, n)) @ np.column_stack([a0, b0]) / np.linalg.norm(nn)
    J[3:, 2:] = np.eye(3)
    return RefinedPlane(n, C, float(n @ C), rms, J @ cov_p @ J.T, float(np.sqrt(sigma2)))
