"""Is K determined by these views? Conditioning of the IAC system and the diversity of the poses.

Every linear method of Zhang & Li ends in the same homogeneous system ``A theta = 0`` on the
image of the absolute conic (IAC), two independent rows per view, in the coordinates of
:func:`labtool.calib.polygon.image_normaliser`. K is determined when that system has a
one-dimensional null space that stands clear of the noise:

* ``gap = s[-2] / s[0]`` of the (row-normalised, column-scaled, reduced) system: the second
  smallest singular value against the largest. It is ~0 when a second null direction exists
  (every view adds the same two rows: all planes parallel), whatever the noise.
* ``sv_ratio = s[-1] / s[-2]``: the residual of the solution against the next direction. A
  well-determined solution has ``s[-1]`` at the noise level and ``s[-2]`` at the level of the
  geometry (ratio << 1); a near-degenerate one has both at the noise level (ratio ~ 1). It is 0
  when there are no redundant rows (the minimum number of views), so it is never used alone.

The known critical configurations of plane-based calibration (Sturm & Maybank 1999; Zhang 2000)
are read off the planes' vanishing lines ``l_k`` (pixels): the normals ``n_k ~ K^T l_k``.
All planes parallel: every ``l_k`` is the same line (the normals coincide, for any K). All planes
tilted about one common axis: every ``l_k`` passes through the vanishing point of that axis (the
normals lie on one great circle, again for any K). With a K the tilt of each view and its tilt
axis in the image (the direction of ``l_k`` for square pixels) are reported as a
:class:`PoseDiversity`.

Policy (the numbers are measured in ``tests/calib/test_degeneracy.py`` and by the experiments
quoted at the thresholds below): refuse (``status == "undetermined"``, the caller raises
:class:`labtool.errors.DegenerateInputError` with the advice) when the spectrum says K is not
determined, when the normals show all planes parallel or all tilted about one axis, or when the
K that comes out is not a camera (non-positive-definite IAC, focal length or principal point
far outside the image's range); warn (``"weak"``) when K is determined but poorly.

Pure: no I/O. Conventions: pixels with centres at integer coordinates; angles in degrees in the
reported numbers (``*_deg``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import DegenerateInputError

# --- thresholds ---------------------------------------------------------------------------------
# The numbers in the comments are from 1280x960, f = 1100 px, dodecagon vertices with Gaussian
# noise 0.05-1.0 px (see the module docstring of tests/calib/test_degeneracy.py for the protocol).

# gap = s[-2] / s[0] below this: K undetermined (refused). Measured, 1500 random 2-4 view sets at
# 0.1 px: gap < 0.005: fx error median 16 %, up to 50 %; 0.01-0.02: median 3.4 %, up to 137 %;
# 0.02-0.05: median 2.2 %, max 8.7 %; >= 0.2: median 0.36 %, max 3.6 %. Parallel planes:
# noise-free ~1e-15, at 0.05-0.2 px 3e-5 .. 0.014 (1 px: up to 0.07). Good 12-view sets: >= 0.28.
GAP_UNDETERMINED = 0.02
# ... below this (but above the refusal): weakly determined (a warning).
GAP_WEAK = 0.1
# sv_ratio = s[-1] / s[-2] above this: the solution is not separated from the noise (secondary:
# parallel sets spread over 0.003-0.93; good 12-view sets <= 0.03 at 0.2 px, <= 0.17 at 1 px).
RATIO_UNDETERMINED = 0.5
RATIO_WEAK = 0.25
# RMS angle (deg) of the plane normals from their mean below this: all planes parallel.
# Parallel sets: <= 1.2 deg at 0.2 px (the normals do not depend on K); good 12-view sets >= 25.
PARALLEL_DEG = 2.0
# The normals' RMS angle out of their best common great circle, relative to their spread, below
# ONE_AXIS_REL with ONE_AXIS_MIN_VIEWS or more views: every view is tilted about one common axis.
# Measured at 0.1-0.2 px: one-axis sets <= 0.017 (12 views), p99 0.04 (4 views); random good sets
# (400 each) min 0.31 with 12 views, 0.09 with 8, below 0.12 in 7 % of 4-view and 21 % of 3-view
# sets, hence no test below 4 views (any two planes share a direction; three nearly always
# nearly do). Policy, not algebra: with three or more distinct tilts about one axis the IAC is
# still determined (the linear errors grow 1.5-4x).
ONE_AXIS_REL = 0.05
ONE_AXIS_WEAK_REL = 0.12
ONE_AXIS_MIN_VIEWS = 4
# A K outside these bounds is not a camera: focal length in [0.05, 20] x the image width, the
# principal point at most 1.5 image sizes outside the image, aspect fx / fy within [1/3, 3]. Far
# outside the "[0.1, 10] x width, in the image" of real cameras on purpose: callers (and tests)
# may pass an image size that only sets the coordinate normalisation.
FOCAL_RANGE = (0.05, 20.0)
PRINCIPAL_POINT_MARGIN = 1.5
ASPECT_RANGE = (1 / 3, 3.0)
# Tilt of every view below this (deg): the linear solution is poorly conditioned (a warning).
SMALL_TILT_DEG = 10.0
# Fraction of the cells of an 8 x 6 grid the features touch, below which a warning is given.
COVERAGE_GRID = (8, 6)
COVERAGE_WEAK = 0.1

TILT_ADVICE = "tilt the pattern 20-60 degrees about at least two different axes (30 degrees or more apart)"


@dataclass(frozen=True)
class PoseDiversity:
    """How varied the views' plane orientations are.

    n_views: views with a vanishing line.
    tilt_deg: per view, the angle between the plane normal and the optical axis.
    tilt_range_deg: max - min of ``tilt_deg``.
    axis_deg: per view, the direction of its tilt axis in the image, [0, 180) (x right, y down).
    axis_resultant: resultant length of the doubled axis angles, weighted by sin(tilt): 1 when
        every view is tilted about the same image direction, ~0 for well-spread axes.
    axis_spread_deg: the circular standard deviation of the axis directions (from the resultant).
    normal_spread_deg: RMS angle of the plane normals from their mean (0: all planes parallel).
    common_axis_deg: RMS angle of the normals out of their best-fitting great circle (0: every
        plane contains one common direction, i.e. all tilts are about one axis, which need not
        lie in the image plane).
    common_axis_rel: ``common_axis_deg / normal_spread_deg`` (scale-free; needs 3 views).
    coverage: fraction of a coarse image grid touched by the features (None if not given).
    from_K: whether the numbers used a calibrated K (else a nominal one: angles approximate; the
        parallel / one-axis tests do not depend on K).
    """

    n_views: int
    tilt_deg: tuple[float, ...]
    tilt_range_deg: float
    axis_deg: tuple[float, ...]
    axis_resultant: float
    axis_spread_deg: float
    normal_spread_deg: float
    common_axis_deg: float
    common_axis_rel: float
    coverage: float | None
    from_K: bool

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tilt_deg"] = list(self.tilt_deg)
        d["axis_deg"] = list(self.axis_deg)
        return d


@dataclass(frozen=True)
class Determinacy:
    """Whether the views determine K, with the numbers behind the verdict.

    status: ``"ok"``, ``"weak"`` (K is given, with ``warnings``) or ``"undetermined"`` (refuse).
    reason / advice: operator-level text for a refusal (empty when not refused).
    warnings: one line each, for a weak determination.
    singular_values: of the reduced system, descending, padded with zeros to ``n_unknowns``.
    gap, sv_ratio: ``s[-2] / s[0]`` and ``s[-1] / s[-2]`` (see the module docstring).
    """

    status: str
    reason: str
    advice: str
    n_views: int
    need_views: int
    n_unknowns: int
    singular_values: tuple[float, ...]
    gap: float
    sv_ratio: float
    diversity: PoseDiversity | None
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "reason": self.reason,
            "advice": self.advice,
            "n_views": self.n_views,
            "need_views": self.need_views,
            "n_unknowns": self.n_unknowns,
            "singular_values": list(self.singular_values),
            "gap": self.gap,
            "sv_ratio": self.sv_ratio,
            "diversity": None if self.diversity is None else self.diversity.to_dict(),
            "warnings": list(self.warnings),
        }

    def raise_if_undetermined(self) -> None:
        """Raise :class:`DegenerateInputError` (with the advice) for ``"undetermined"``."""
        if self.status == "undetermined":
            raise DegenerateInputError(self.reason, advice=self.advice)


# --- the IAC system -----------------------------------------------------------------------------


def n_unknowns(*, zero_skew: bool, square_pixels: bool) -> int:
    """Unknowns of the reduced IAC vector: 6, 5 with zero skew, 4 with square pixels as well."""
    return 4 if square_pixels else 5 if zero_skew else 6


def view_constraints(rows: np.ndarray) -> np.ndarray:
    """The (at most 2, 6) orthonormal constraints one view puts on the IAC.

    A view gives two independent rows (circular points), or many rows of rank two (the concentric
    orthogonality rows, one per contour point); reducing each to its two principal directions
    weighs every view alike, whatever the method.
    """
    A = np.atleast_2d(np.asarray(rows, float))
    if len(A) <= 2:
        return A / np.linalg.norm(A, axis=1, keepdims=True)
    _, _, vt = np.linalg.svd(A, full_matrices=False)
    return vt[:2]


def reduced_system(rows: np.ndarray, *, zero_skew: bool, square_pixels: bool) -> np.ndarray:
    """The columns of ``rows`` (M, 6) for the unknowns actually solved (as
    :func:`labtool.geometry.iac.solve_iac`), each column scaled to unit norm."""
    A = np.asarray(rows, float)
    if square_pixels:
        B = np.column_stack([A[:, 0] + A[:, 2], A[:, 3], A[:, 4], A[:, 5]])
    elif zero_skew:
        B = A[:, [0, 2, 3, 4, 5]]
    else:
        B = A
    scale = np.linalg.norm(B, axis=0)
    scale[scale == 0] = 1.0
    return B / scale


def constraint_spectrum(
    view_rows: Sequence[np.ndarray], *, zero_skew: bool, square_pixels: bool
) -> tuple[np.ndarray, float, float]:
    """``(singular_values, gap, sv_ratio)`` of the stacked per-view constraints (see the module
    docstring); the singular values are padded with zeros to the number of unknowns."""
    n = n_unknowns(zero_skew=zero_skew, square_pixels=square_pixels)
    if not view_rows:
        return np.zeros(n), 0.0, 1.0
    B = reduced_system(
        np.vstack([view_constraints(r) for r in view_rows]), zero_skew=zero_skew, square_pixels=square_pixels
    )
    s = np.linalg.svd(B, compute_uv=False)
    s = np.concatenate([s, np.zeros(max(0, n - len(s)))])[:n]
    gap = float(s[-2] / s[0]) if s[0] > 0 else 0.0
    ratio = float(s[-1] / s[-2]) if s[-2] > 0 else 1.0
    return s, gap, ratio


# --- poses --------------------------------------------------------------------------------------


def nominal_K(image_size: tuple[int, int]) -> np.ndarray:
    """A stand-in camera (focal length = the larger image side, centred) for angles before a
    K is known; the parallel and one-axis tests do not depend on it."""
    w, h = image_size
    f = float(max(w, h))
    return np.array([[f, 0.0, (w - 1) / 2], [0.0, f, (h - 1) / 2], [0.0, 0.0, 1.0]])


def plane_normals(lines_px: Sequence[np.ndarray], K: np.ndarray) -> np.ndarray:
    """Unit plane normals (N, 3) in the camera frame, ``n ~ K^T l``, signed towards +z."""
    N = np.array([K.T @ np.asarray(l, float) for l in lines_px]).reshape(-1, 3)
    N = N / np.linalg.norm(N, axis=1, keepdims=True)
    return N * np.where(N[:, 2] < 0, -1.0, 1.0)[:, None]


def image_coverage(points: Sequence[np.ndarray], image_size: tuple[int, int], grid=COVERAGE_GRID) -> float:
    """Fraction of the cells of a ``grid`` (columns, rows) over the image that hold a feature."""
    w, h = image_size
    gx, gy = grid
    hit = np.zeros((gy, gx), bool)
    for p in points:
        p = np.asarray(p, float).reshape(-1, 2)
        ok = (p[:, 0] >= -0.5) & (p[:, 0] < w - 0.5) & (p[:, 1] >= -0.5) & (p[:, 1] < h - 0.5)
        ix = np.clip(((p[ok, 0] + 0.5) * gx / w).astype(int), 0, gx - 1)
        iy = np.clip(((p[ok, 1] + 0.5) * gy / h).astype(int), 0, gy - 1)
        hit[iy, ix] = True
    return float(hit.mean())


def pose_diversity(
    lines_px: Sequence[np.ndarray],
    image_size: tuple[int, int],
    K: np.ndarray | None = None,
    points: Sequence[np.ndarray] | None = None,
) -> PoseDiversity:
    """:class:`PoseDiversity` of the views whose vanishing lines (3,) in pixels are given.

    ``K`` (None: :func:`nominal_K`) sets the tilt angles; ``points`` (per view (M, 2) px) the
    coverage.
    """
    Kc = nominal_K(image_size) if K is None else np.asarray(K, float)
    N = plane_normals(lines_px, Kc) if len(lines_px) else np.zeros((0, 3))
    cov = None if points is None else image_coverage(points, image_size)
    if len(N) == 0:
        return PoseDiversity(0, (), 0.0, (), 1.0, 0.0, 0.0, 0.0, 0.0, cov, K is not None)
    tilt = np.degrees(np.arccos(np.clip(N[:, 2], -1.0, 1.0)))
    # tilt axis = z x n, in the image plane: direction (-n_y, n_x), i.e. along the vanishing line
    axis = np.degrees(np.arctan2(N[:, 0], -N[:, 1])) % 180.0
    wgt = np.sin(np.radians(tilt))
    z = np.sum(wgt * np.exp(2j * np.radians(axis)))
    res = float(abs(z) / wgt.sum()) if wgt.sum() > 0 else 1.0
    spread = float(np.degrees(0.5 * np.sqrt(-2.0 * np.log(max(res, 1e-300))))) if res < 1 else 0.0
    mean = N.mean(axis=0)
    mean /= np.linalg.norm(mean)
    normal_spread = float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(N @ mean, -1.0, 1.0)) ** 2))))
    lam = np.linalg.eigvalsh(N.T @ N / len(N))
    common = float(np.degrees(np.arcsin(np.sqrt(np.clip(lam[0], 0.0, 1.0)))))
    return PoseDiversity(
        n_views=len(N),
        tilt_deg=tuple(float(t) for t in tilt),
        tilt_range_deg=float(tilt.max() - tilt.min()),
        axis_deg=tuple(float(a) for a in axis),
        axis_resultant=res,
        axis_spread_deg=spread,
        normal_spread_deg=normal_spread,
        common_axis_deg=common,
        common_axis_rel=common / normal_spread if normal_spread > 0 else 0.0,
        coverage=cov,
        from_K=K is not None,
    )


def implausible_K(K: np.ndarray, image_size: tuple[int, int]) -> str:
    """Why ``K`` (3, 3) cannot be this camera's, or "" if it is plausible."""
    w, h = image_size
    K = np.asarray(K, float)
    if not np.all(np.isfinite(K)):
        return "the linear solution is not finite"
    fx, fy = K[0, 0], K[1, 1]
    lo, hi = FOCAL_RANGE[0] * w, FOCAL_RANGE[1] * w
    if not (lo <= fx <= hi and lo <= fy <= hi):
        return f"the focal length came out as {fx:.0f} x {fy:.0f} px, outside {lo:.0f}-{hi:.0f} px"
    if not ASPECT_RANGE[0] <= fx / fy <= ASPECT_RANGE[1]:
        return f"the pixel aspect ratio came out as {fx / fy:.2f}"
    m = PRINCIPAL_POINT_MARGIN
    if not (-m * w <= K[0, 2] <= (1 + m) * w and -m * h <= K[1, 2] <= (1 + m) * h):
        return f"the principal point came out at ({K[0, 2]:.0f}, {K[1, 2]:.0f}) px, far outside the image"
    return ""


# --- the verdict --------------------------------------------------------------------------------


def assess_determinacy(
    view_rows: Sequence[np.ndarray],
    *,
    n_views: int,
    need_views: int,
    image_size: tuple[int, int],
    zero_skew: bool = True,
    square_pixels: bool = False,
    lines_px: Sequence[np.ndarray] | None = None,
    points: Sequence[np.ndarray] | None = None,
    K: np.ndarray | None = None,
    solve_error: DegenerateInputError | None = None,
) -> Determinacy:
    """Decide whether the views determine K.

    Parameters
    ----------
    view_rows: per usable view, its IAC rows (k, 6) in normalised image coordinates.
    n_views: usable views; need_views: the minimum for the camera model.
    image_size: ``(width, height)`` px.
    zero_skew, square_pixels: the camera model solved (sets the unknowns).
    lines_px: per usable view, its vanishing line (3,) in pixels (for the pose diversity).
    points: per usable view, its features (M, 2) px (for the coverage).
    K: the linear solution, if it could be computed; checked for plausibility.
    solve_error: the error of the IAC solve if it failed (K is None).
    """
    n = n_unknowns(zero_skew=zero_skew, square_pixels=square_pixels)
    s, gap, ratio = constraint_spectrum(view_rows, zero_skew=zero_skew, square_pixels=square_pixels)
    bad_K = "" if K is None else implausible_K(K, image_size)
    div_K = K if (K is not None and not bad_K) else None
    div = None if lines_px is None else pose_diversity(lines_px, image_size, div_K, points)
    base = dict(
        n_views=n_views,
        need_views=need_views,
        n_unknowns=n,
        singular_values=tuple(float(x) for x in s),
        gap=gap,
        sv_ratio=ratio,
        diversity=div,
    )

    def refuse(reason: str, advice: str) -> Determinacy:
        return Determinacy("undetermined", reason, advice, **base)

    if n_views < need_views:
        return refuse(
            f"{n_views} usable view{'s' if n_views != 1 else ''}, need at least {need_views}",
            "capture more views of the whole pattern, " + TILT_ADVICE,
        )
    if div is not None and div.n_views >= 2 and div.normal_spread_deg < PARALLEL_DEG:
        return refuse(
            f"all views show the pattern in parallel planes (normals within {div.normal_spread_deg:.1f} "
            "degrees): moving the pattern without turning it does not determine the focal length",
            TILT_ADVICE,
        )
    if div is not None and div.n_views >= ONE_AXIS_MIN_VIEWS and div.common_axis_rel < ONE_AXIS_REL:
        return refuse(
            "all views are tilted about nearly the same axis (the planes depart from one common axis "
            f"by {div.common_axis_deg:.1f} degrees RMS, image tilt-axis spread "
            f"{div.axis_spread_deg:.0f} degrees)",
            "tilt the pattern about a second axis, at least 30 degrees apart from the first, in "
            "several views",
        )
    if gap < GAP_UNDETERMINED or ratio > RATIO_UNDETERMINED:
        return refuse(
            "the views do not determine the camera (IAC singular values: gap "
            f"{gap:.1e}, ratio {ratio:.2f})",
            TILT_ADVICE,
        )
    if K is None:
        msg = solve_error.message if solve_error is not None else "the linear solution failed"
        return refuse(msg, (solve_error.advice if solve_error is not None else None) or TILT_ADVICE)
    if bad_K:
        return refuse(f"the views do not determine the camera: {bad_K}", TILT_ADVICE)
    warnings = []
    if gap < GAP_WEAK or ratio > RATIO_WEAK:
        warnings.append(
            f"K is weakly determined (IAC singular values: gap {gap:.1e}, ratio {ratio:.2f}): "
            + TILT_ADVICE
        )
    if div is not None:
        if div.n_views >= ONE_AXIS_MIN_VIEWS and div.common_axis_rel < ONE_AXIS_WEAK_REL:
            warnings.append(
                f"the views are tilted about nearly one axis ({div.common_axis_deg:.1f} degrees from a "
                "common axis): tilt the pattern about a second axis, at least 30 degrees apart"
            )
        if div.from_K and div.tilt_deg and max(div.tilt_deg) < SMALL_TILT_DEG:
            warnings.append(
                f"every view is tilted less than {SMALL_TILT_DEG:.0f} degrees: the focal length is "
                "poorly determined; tilt the pattern 20-60 degrees"
            )
        if div.coverage is not None and div.coverage < COVERAGE_WEAK:
            warnings.append(
                f"the pattern covers {div.coverage * 100:.0f} % of the image: move it towards the "
                "corners in some views to constrain the lens distortion"
            )
    return Determinacy("weak" if warnings else "ok", "", "", **base, warnings=tuple(warnings))


def checked_linear_solution(
    view_rows: Sequence[np.ndarray],
    solve: Callable[[], np.ndarray],
    *,
    need_views: int,
    image_size: tuple[int, int],
    zero_skew: bool,
    square_pixels: bool,
    lines_px: Sequence[np.ndarray] | None = None,
    points: Sequence[np.ndarray] | None = None,
) -> tuple[np.ndarray, Determinacy]:
    """Run ``solve()`` (the linear K, pixels) and assess it; returns ``(K, determinacy)``.

    Raises :class:`DegenerateInputError` with advice when the views do not determine K (never
    returns a K then), including when ``solve`` fails or gives an implausible camera.
    """
    K, err = None, None
    if len(view_rows) >= need_views:
        try:
            K = solve()
        except DegenerateInputError as e:
            err = e
    det = assess_determinacy(
        view_rows,
        n_views=len(view_rows),
        need_views=need_views,
        image_size=image_size,
        zero_skew=zero_skew,
        square_pixels=square_pixels,
        lines_px=lines_px,
        points=points,
        K=K,
        solve_error=err,
    )
    det.raise_if_undetermined()
    assert K is not None
    return K, det
