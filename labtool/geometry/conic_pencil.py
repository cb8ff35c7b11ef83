"""Intersections of two conics and the concentric-circle eigenproblem (Zhang & Li 3.3, 3.4).

Two conics meet in four points (complex in general). The images of two coplanar circles meet in
the two imaged circular points (a complex-conjugate pair) and, if the circles cross, in two real
points. Three routes are provided:

* :func:`intersect_conics` - the pencil of conics (the recommended route). The degenerate
  members ``E1 - lambda E2`` of the pencil are the generalised eigenvalues of ``(E1, E2)``; each
  is a pair of lines through the four points. A *real* degenerate member is split into its two
  lines (Richter-Gebert's adjugate method), and each line is intersected with ``E1``. Working
  with a real member keeps every intersection either exactly real or an exact conjugate pair.
* :func:`intersect_conics_quartic` - the book's reference: eliminate ``u`` (3.8), solve the
  quartic in ``v`` (3.9) through its depressed form (3.10) with the corrected substitution
  ``v = y - b / (4a)``, back-substitute ``u`` without the sign ambiguity (spec 3.3).
* :func:`concentric_centre` - the first-order polynomial eigenvalue problem
  ``(sigma E2 - E1) c = 0`` (3.15): the imaged centre of two concentric circles is the
  eigenvector of the distinct eigenvalue, and the vanishing line is its polar ``E c`` (3.12).

Conics follow ``labtool.geometry.conics`` (``m^T E m = 0`` for ``m = (u, v, 1)``, pixels). All
three routes work in internally normalised coordinates (a similarity that maps the ellipses to
unit size) and return results in the caller's coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._checks import check_shape
from ..errors import DegenerateInputError
from .conics import ellipse_parameters, intersect_line_conic, is_ellipse


def conic_normaliser(*conics: np.ndarray) -> np.ndarray:
    """Similarity ``T`` (3, 3) moving the ellipses' mean centre to 0 and their mean semi-axis to 1.

    Non-ellipses are ignored; with none, ``T`` is the identity. Map a conic with
    ``T^-T E T^-1`` and a point back with ``T^-1``.
    """
    centres, sizes = [], []
    for E in conics:
        if is_ellipse(E):
            c, a, b, _ = ellipse_parameters(E)
            centres.append(c)
            sizes.append(0.5 * (a + b))
    if not centres:
        return np.eye(3)
    c = np.mean(centres, axis=0)
    s = 1.0 / float(np.mean(sizes))
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _to_normalised(E: np.ndarray, T: np.ndarray) -> np.ndarray:
    Ti = np.linalg.inv(T)
    En = Ti.T @ np.asarray(E, float) @ Ti
    return En / np.linalg.norm(En)


def split_degenerate_conic(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two lines ``g, h`` (3,) of a degenerate conic ``D ~ g h^T + h g^T`` (real or complex).

    Richter-Gebert's method: the adjugate of a line pair is ``-p p^T`` with ``p = g x h`` the
    lines' meeting point; ``D + [p]_x`` is then the rank-1 matrix ``g h^T``, whose largest row
    and column give the lines. A double line (rank 1, ``adj(D) = 0``) is returned twice.
    """
    check_shape(D, (3, 3), "D")
    D = np.asarray(D)
    D = D / np.abs(D).max()
    # adjugate of a symmetric 3x3 matrix from its cofactors
    B = np.empty((3, 3), dtype=D.dtype)
    for i in range(3):
        for j in range(3):
            rows = [r for r in range(3) if r != i]
            cols = [c for c in range(3) if c != j]
            minor = D[np.ix_(rows, cols)]
            B[j, i] = (-1) ** (i + j) * (minor[0, 0] * minor[1, 1] - minor[0, 1] * minor[1, 0])
    diag = np.diag(B)
    i = int(np.argmax(np.abs(diag)))
    if abs(diag[i]) < 1e-12:  # rank 1: a double line D = g g^T
        k = int(np.argmax(np.abs(np.diag(D))))
        g = D[:, k] / np.sqrt(complex(D[k, k]))
        g = np.real_if_close(g, tol=1e6)
        return g, g
    beta = np.sqrt(-diag[i] + 0j)
    p = B[:, i] / beta
    Mp = np.array([[0, p[2], -p[1]], [-p[2], 0, p[0]], [p[1], -p[0], 0]])
    C = D + Mp
    r, c = np.unravel_index(int(np.argmax(np.abs(C))), C.shape)
    g, h = C[r, :], C[:, c]
    return np.real_if_close(g, tol=1e6), np.real_if_close(h, tol=1e6)


@dataclass
class ConicIntersection:
    """The four intersections of two conics, from :func:`intersect_conics`.

    points: (4, 3) complex homogeneous points, each of unit complex norm, in the caller's
        coordinates. Rows ``2k, 2k + 1`` lie on ``lines[k]``.
    real: (4,) bool, exactly real points (a line meeting ``E1`` in two real points).
    lines: (2, 3) the two lines of the degenerate pencil member used (real, unit norm).
    pencil_lambda: the real generalised eigenvalue used (``E1 - lambda E2`` degenerate,
        normalised coordinates).
    eigenvalues: (3,) all generalised eigenvalues of the normalised pair.
    """

    points: np.ndarray
    real: np.ndarray
    lines: np.ndarray
    pencil_lambda: float
    eigenvalues: np.ndarray


def intersect_conics(E1: np.ndarray, E2: np.ndarray) -> ConicIntersection:
    """The four intersection points of conics ``E1, E2`` (3, 3) by the pencil of conics.

    A real degenerate member ``E1 - lambda E2`` is split into two real lines, each intersected
    with ``E1`` (:func:`labtool.geometry.intersect_line_conic`). When several real members exist
    (disjoint or nested circles: two conjugate pairs), the one whose lines are the most distinct
    is used.

    Raises :class:`DegenerateInputError` when the conics coincide or share a line.
    """
    check_shape(E1, (3, 3), "E1")
    check_shape(E2, (3, 3), "E2")
    T = conic_normaliser(E1, E2)
    A, B = _to_normalised(E1, T), _to_normalised(E2, T)
    if min(np.abs(A - B).max(), np.abs(A + B).max()) < 1e-12:
        raise DegenerateInputError("the two conics are the same: they have no finite set of intersections")
    w = scipy.linalg.eigvals(A, B)
    finite = np.isfinite(w)
    scale = np.abs(w[finite]).max() if finite.any() else 1.0
    cands = [lam.real for lam in w[finite] if abs(lam.imag) <= 1e-9 * max(scale, 1.0)]
    if not cands:  # cannot happen for a real cubic, but guard against rounding
        cands = [float(w[finite][np.argmin(np.abs(w[finite].imag))].real)]
    best = None
    for lam in cands:
        D = A - lam * B
        s = np.linalg.svd(D, compute_uv=False)
        quality = s[1] / s[0]  # distinct lines: rank 2 well separated from rank 1
        try:
            g, h = split_degenerate_conic(D)
        except (np.linalg.LinAlgError, FloatingPointError):  # pragma: no cover
            continue
        if np.iscomplexobj(g) or np.iscomplexobj(h):
            quality *= 1e-3  # complex lines: usable but not preferred
        if best is None or quality > best[0]:
            best = (quality, lam, g, h)
    if best is None:  # pragma: no cover
        raise DegenerateInputError("the two conics have no degenerate pencil member that splits")
    _, lam, g, h = best
    Ti = np.linalg.inv(T)
    pts, real, lines = [], [], []
    for line in (g, h):
        line = np.asarray(line)
        if np.iscomplexobj(line):
            line = line.real if np.abs(line.imag).max() < 1e-9 * np.abs(line).max() else line
        if np.iscomplexobj(line):  # a conjugate pair of lines: intersect in complex arithmetic
            m1, m2 = _intersect_complex_line_conic(line, A)
            disc = -1.0
            is_real = False
        else:
            m1, m2, disc = intersect_line_conic(line / np.linalg.norm(line), A)
            is_real = disc >= 0
        for m in (m1, m2):
            p = Ti @ m
            pts.append(p / np.linalg.norm(p))
            real.append(is_real)
        ln = T.T @ np.real(line)
        lines.append(ln / np.linalg.norm(ln))
    return ConicIntersection(np.array(pts), np.array(real), np.array(lines), float(lam), w)


def _intersect_complex_line_conic(l: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both intersections of a complex line with a conic (complex arithmetic, unit points)."""
    _, _, vh = np.linalg.svd(l.reshape(1, 3).astype(complex))
    p, q = vh[1].conj(), vh[2].conj()
    a, b, c = q @ E @ q, p @ E @ q, p @ E @ p
    root = np.sqrt(b * b - a * c)
    out = []
    for tau in ((-b + root) / a, (-b - root) / a):
        m = p + tau * q
        out.append(m / np.linalg.norm(m))
    return out[0], out[1]


def intersect_conics_quartic(E1: np.ndarray, E2: np.ndarray) -> np.ndarray:
    """The book's reference solver (3.6)-(3.10): the four intersections as (4, 2) complex ``(u, v)``.

    With ``a_i = E11, b_i = E22, c_i = 2E12, d_i = 2E13, e_i = 2E23, f_i = E33`` (3.6)/(3.7),
    ``B_i(v) = c_i v + d_i`` and ``C_i(v) = b_i v^2 + e_i v + f_i``, the resultant in ``u`` is the
    quartic ``(a1 C2 - a2 C1)^2 - (a1 B2 - a2 B1)(B1 C2 - B2 C1)`` (3.9). It is depressed by
    ``v = y - b / (4a)`` (3.10; the printed sign is wrong), solved by companion-matrix eigenvalues,
    and ``u = (a1 C2 - a2 C1) / (a2 B1 - a1 B2)``. Computed in normalised coordinates (as the
    pencil route) and mapped back. Ill-conditioned near double roots (concentric circles).
    """
    check_shape(E1, (3, 3), "E1")
    check_shape(E2, (3, 3), "E2")
    T = conic_normaliser(E1, E2)
    A, B = _to_normalised(E1, T), _to_normalised(E2, T)
    coef = [(E[0, 0], E[1, 1], 2 * E[0, 1], 2 * E[0, 2], 2 * E[1, 2], E[2, 2]) for E in (A, B)]
    (a1, b1, c1, d1, e1, f1), (a2, b2, c2, d2, e2, f2) = coef
    P = np.polysub(np.multiply(a1, [b2, e2, f2]), np.multiply(a2, [b1, e1, f1]))
    Q = np.polysub(np.multiply(a1, [c2, d2]), np.multiply(a2, [c1, d1]))
    R = np.polysub(np.polymul([c1, d1], [b2, e2, f2]), np.polymul([c2, d2], [b1, e1, f1]))
    quartic = np.polysub(np.polymul(P, P), np.polymul(Q, R))
    quartic = np.concatenate([np.zeros(5 - len(quartic)), quartic])
    a, b, c, d, e = quartic
    if abs(a) < 1e-14 * np.abs(quartic).max():
        raise DegenerateInputError(
            "the quartic of the book's elimination degenerates (an intersection at infinity in v)",
            advice="use the pencil-of-conics solver (intersect_conics)",
        )
    p = (8 * a * c - 3 * b**2) / (8 * a**2)
    q = (b**3 - 4 * a * b * c + 8 * a**2 * d) / (8 * a**3)
    r = (-3 * b**4 + 256 * a**3 * e - 64 * a**2 * b * d + 16 * a * b**2 * c) / (256 * a**4)
    ys = np.roots([1.0, 0.0, p, q, r]).astype(complex)
    vs = ys - b / (4 * a)
    out = []
    for v in vs:
        den = a2 * np.polyval([c1, d1], v) - a1 * np.polyval([c2, d2], v)
        num = np.polyval(P, v)
        if abs(den) > 1e-10 * (abs(num) + 1):
            u = num / den
        else:  # both conics give the same u-quadratic here: take the root of (3.6) fitting (3.7)
            Bv, Cv = np.polyval([c1, d1], v), np.polyval([b1, e1, f1], v)
            disc = np.sqrt(Bv * Bv - 4 * a1 * Cv + 0j)
            us = [(-Bv + disc) / (2 * a1), (-Bv - disc) / (2 * a1)]
            u = min(
                us, key=lambda x: abs(a2 * x * x + np.polyval([c2, d2], v) * x + np.polyval([b2, e2, f2], v))
            )
        out.append((u, v))
    uv = np.array(out, complex)
    Ti = np.linalg.inv(T)
    h = np.c_[uv, np.ones(4)] @ Ti.T
    return h[:, :2] / h[:, 2:]


@dataclass
class ConcentricSolution:
    """The imaged centre and vanishing line of two concentric circles (book 3.4.2).

    centre: (2,) px, the image of the common centre.
    vanishing_line: (3,) unit norm, oriented so that the ellipses' centres are on its positive
        side (``l . (u, v, 1) > 0`` on the image of the plane).
    eigenvalues: (3,) complex generalised eigenvalues of the normalised pair ``(E1, E2)``.
    distinct: index of the distinct eigenvalue in ``eigenvalues``.
    split: |difference| of the two nearly equal eigenvalues over the distance to the distinct
        one: 0 without noise, grows with noise (a quality indicator).
    """

    centre: np.ndarray
    vanishing_line: np.ndarray
    eigenvalues: np.ndarray
    distinct: int
    split: float


def concentric_centre(E1: np.ndarray, E2: np.ndarray) -> ConcentricSolution:
    """Imaged centre and vanishing line of two concentric circles from their images ``E1, E2``.

    Solves ``(sigma E2 - E1) c = 0`` as the generalised eigenproblem ``eig(E1, E2)``; the
    eigenvalue that is farthest from the other two (a rule free of the conics' scales) is the
    distinct one, and the real part of its eigenvector is ``c``. The vanishing line is the
    average of the unit polars ``E1 c`` and ``E2 c`` (Result 3.2).

    Raises :class:`DegenerateInputError` if the conics are not ellipses, are the same circle
    (``r1 = r2``: no distinct eigenvalue) or the centre comes out at infinity.
    """
    check_shape(E1, (3, 3), "E1")
    check_shape(E2, (3, 3), "E2")
    if not (is_ellipse(E1) and is_ellipse(E2)):
        raise DegenerateInputError("the concentric-circle images must both be ellipses")
    T = conic_normaliser(E1, E2)
    A, B = _to_normalised(E1, T), _to_normalised(E2, T)
    w, V = scipy.linalg.eig(A, B)
    if not np.all(np.isfinite(w)):
        raise DegenerateInputError("the second ellipse is singular: no concentric-circle eigenproblem")
    gaps = [min(abs(w[k] - w[j]) for j in range(3) if j != k) for k in range(3)]
    k = int(np.argmax(gaps))
    others = [j for j in range(3) if j != k]
    spread = float(np.abs(w).max())
    if gaps[k] < 1e-6 * spread:
        raise DegenerateInputError(
            "the two ellipses are images of the same circle (equal radii): the centre is undetermined",
            advice="use two concentric circles of clearly different radii (e.g. a ratio of 3)",
        )
    c = np.real(V[:, k] * np.exp(-1j * np.angle(V[np.argmax(np.abs(V[:, k])), k])))
    c = np.linalg.inv(T) @ c
    if abs(c[2]) < 1e-12 * np.linalg.norm(c):
        raise DegenerateInputError(
            "the imaged centre lies at infinity: the ellipses are not concentric circles"
        )
    c = c / c[2]
    l1, l2 = np.asarray(E1, float) @ c, np.asarray(E2, float) @ c
    l1, l2 = l1 / np.linalg.norm(l1), l2 / np.linalg.norm(l2)
    if l1 @ l2 < 0:
        l2 = -l2
    l = l1 + l2
    l = l / np.linalg.norm(l)
    if l @ c < 0:
        l = -l
    split = float(abs(w[others[0]] - w[others[1]]) / gaps[k])
    return ConcentricSolution(c[:2].copy(), l, w, k, split)
