"""Line-based lens-distortion correction (Zhang & Li 3.5) and the plumb-line check.

The book's six-parameter model (3.19)-(3.20), with the spec's corrections [R]: the ideal point is
the real (observed) point plus a displacement, ``m = m_r + delta(m_r)``, and in normalised
coordinates ``x = (u - u0) / rho, y = (v - v0) / rho`` about the distortion centre ``(u0, v0)``::

    r2 = x^2 + y^2
    du = k1 x r2 + p1 (3x^2 + y^2) + 2 p2 x y + s1 r2
    dv = k2 y r2 + p2 (x^2 + 3y^2) + 2 p1 x y + s2 r2      ("standard", default)
    dv = k2 y r2 + p2 (3x^2 + y^2) + 2 p1 x y + s2 r2      ("as_printed": the book's misprint)

Estimation (3.5.2): per straight line ``j`` a total-least-squares line ``l_j`` through its
*central* points (between the dodecagon's vertices, where distortion is small), then every
*outer* point must satisfy ``a_j (u + du) + b_j (v + dv) + c_j = 0``. With the lines fixed this
is linear in the six parameters: :func:`solve_linear` and the book's Levenberg-Marquardt
:func:`solve_lm` give the same minimiser. :func:`fit_line_distortion` optionally iterates
"correct all points, refit the central lines, re-solve" (not in the book), which removes the
bias of lines fitted to distorted central parts.

Identifiability (spec 5.4): straight lines determine only ``k1, k2, p1 + s1, p2 + s2``; the
differences ``p - s`` drift along a projective gauge. :meth:`BookDistortion.identifiable`
reports the combinations.

OpenCV's model (the renderer's and :class:`labtool.models.camera.CameraModel`'s) distorts the
*ideal* point, ``x_d = x (1 + k1 r^2 + ...)`` in focal-normalised coordinates, so the book's
cubic correction matches it only to first order: ``k_book ~ -k1_cv (rho / f)^2``, and for strong
distortion (k1 = -0.2 at the corners of a 1100 px lens) the cubic-only inverse leaves pixels of
residual. :func:`fit_opencv_lines` therefore runs the same line procedure with OpenCV's model
(needs ``K``: lines fix ``k1 / f^2``, the focal length turns it into ``k1``), and
:func:`book_to_opencv` converts a book model by a least-squares fit over the image.

Units: pixels for image points; the six parameters are dimensionless (normalised by ``rho``);
:meth:`BookDistortion.pixel_parameters` gives ``k / rho^2, p / rho, s / rho``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .. import geometry as g
from .._checks import check_shape
from ..detect.lines import LineObservation, straightness
from ..errors import DegenerateInputError, InputError

PARAM_NAMES = ("k1", "k2", "p1", "p2", "s1", "s2")
TERMS = {"full": PARAM_NAMES, "radial": ("k1", "k2")}
DV_VARIANTS = ("standard", "as_printed")


def distortion_basis(xy: np.ndarray, dv_variant: str = "standard") -> np.ndarray:
    """The displacement of each parameter at normalised points ``xy`` (N, 2): (N, 6, 2).

    ``delta(xy) = basis @ params`` along the last-but-one axis, i.e.
    ``delta = np.einsum("npc,p->nc", basis, params)``.
    """
    check_shape(xy, ("N", 2), "xy")
    if dv_variant not in DV_VARIANTS:
        raise InputError(f"unknown dv_variant {dv_variant!r}", advice=f"use one of {', '.join(DV_VARIANTS)}")
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    z = np.zeros_like(x)
    p2v = x * x + 3 * y * y if dv_variant == "standard" else 3 * x * x + y * y
    cols = [
        (x * r2, z),  # k1
        (z, y * r2),  # k2
        (3 * x * x + y * y, 2 * x * y),  # p1
        (2 * x * y, p2v),  # p2
        (r2, z),  # s1
        (z, r2),  # s2
    ]
    return np.stack([np.stack(c, axis=-1) for c in cols], axis=1)


@dataclass(frozen=True)
class BookDistortion:
    """The book's six-parameter distortion model about ``centre`` with scale ``rho``.

    params: (6,) ``(k1, k2, p1, p2, s1, s2)``, normalised (dimensionless).
    centre: (2,) px, the distortion centre (principal point if known, else the image centre).
    rho: px, the coordinate scale (e.g. half the image width).
    dv_variant: ``"standard"`` or ``"as_printed"`` (see the module docstring).
    """

    params: np.ndarray
    centre: tuple[float, float]
    rho: float
    dv_variant: str = "standard"

    def __post_init__(self) -> None:
        object.__setattr__(self, "params", np.asarray(self.params, float).reshape(6))
        object.__setattr__(self, "centre", (float(self.centre[0]), float(self.centre[1])))
        if not self.rho > 0:
            raise InputError(f"the coordinate scale rho must be positive, got {self.rho}")
        if self.dv_variant not in DV_VARIANTS:
            raise InputError(f"unknown dv_variant {self.dv_variant!r}")

    def normalise(self, uv: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) to normalised coordinates about the centre."""
        return (np.asarray(uv, float) - np.asarray(self.centre)) / self.rho

    def delta(self, uv_real: np.ndarray) -> np.ndarray:
        """Displacement ``ideal - real`` (N, 2) px at real points ``uv_real`` (N, 2) px."""
        xy = self.normalise(uv_real)
        return self.rho * np.einsum("npc,p->nc", distortion_basis(xy, self.dv_variant), self.params)

    def correct(self, uv_real: np.ndarray) -> np.ndarray:
        """Ideal (pinhole) pixels (..., 2) of real pixels (..., 2): ``m_r + delta(m_r)`` (3.19)."""
        uv = np.asarray(uv_real, float)
        flat = uv.reshape(-1, 2)
        return (flat + self.delta(flat)).reshape(uv.shape)

    def distort(self, uv_ideal: np.ndarray, iterations: int = 50) -> np.ndarray:
        """Real pixels (..., 2) seen at ideal pixels (..., 2): the fixed point ``m_r = m - delta(m_r)``.

        Converges for realistic distortion (displacement gradient below 1); spec 5.3.
        """
        uv = np.asarray(uv_ideal, float)
        m = uv.reshape(-1, 2)
        mr = m.copy()
        for _ in range(iterations):
            new = m - self.delta(mr)
            step = np.abs(new - mr).max(initial=0.0)
            mr = new
            if step < 1e-10:
                break
        return mr.reshape(uv.shape)

    def pixel_parameters(self) -> dict[str, float]:
        """The parameters in pixel units: ``k / rho^2`` (px^-2), ``p / rho, s / rho`` (px^-1)."""
        k1, k2, p1, p2, s1, s2 = self.params
        r = self.rho
        return {"k1": k1 / r**2, "k2": k2 / r**2, "p1": p1 / r, "p2": p2 / r, "s1": s1 / r, "s2": s2 / r}

    def identifiable(self) -> dict[str, float]:
        """The combinations straight lines determine: ``k1, k2, p1 + s1, p2 + s2`` (normalised)."""
        k1, k2, p1, p2, s1, s2 = self.params
        return {"k1": k1, "k2": k2, "p1+s1": p1 + s1, "p2+s2": p2 + s2}

    def to_dict(self) -> dict:
        """JSON-ready form (``labtool calibrate lines`` and ``labtool undistort --model``)."""
        return {
            "model": "zhang-li-3.20",
            "params": dict(zip(PARAM_NAMES, map(float, self.params), strict=True)),
            "centre_px": list(self.centre),
            "rho_px": float(self.rho),
            "dv_variant": self.dv_variant,
            "pixel_params": self.pixel_parameters(),
            "identifiable": self.identifiable(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> BookDistortion:
        """Inverse of :meth:`to_dict`; raises :class:`InputError` naming a missing key."""
        try:
            p = data["params"]
            return cls(
                np.array([p[n] for n in PARAM_NAMES], float),
                tuple(data["centre_px"]),
                float(data["rho_px"]),
                data.get("dv_variant", "standard"),
            )
        except KeyError as exc:
            raise InputError(f"the distortion model lacks the key {exc.args[0]!r}") from exc


def _stack_rows(
    lines: np.ndarray, outer: Sequence[np.ndarray], model: BookDistortion, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linear system ``A p = b`` (rows per outer point, normalised units) for the active params."""
    A, b = [], []
    for l, pts in zip(lines, outer, strict=True):
        if len(pts) == 0:
            continue
        xy = model.normalise(pts)
        basis = distortion_basis(xy, model.dv_variant)[:, active, :]
        A.append(basis[..., 0] * l[0] + basis[..., 1] * l[1])
        b.append(-(xy @ l[:2] + l[2]))
    if not A:
        raise DegenerateInputError("no outer points on any line: the distortion is not observable")
    return np.vstack(A), np.concatenate(b)


def solve_linear(
    lines: np.ndarray, outer: Sequence[np.ndarray], model: BookDistortion, terms: str = "full"
) -> BookDistortion:
    """Least-squares parameters for fixed normalised lines (L, 3) and outer points (px) per line.

    ``lines`` are in ``model``'s normalised coordinates with ``a^2 + b^2 = 1``. Parameters not in
    ``terms`` are held at 0. Returns a model with the same centre, scale and variant.
    """
    active = _active(terms)
    A, b = _stack_rows(lines, outer, model, active)
    if np.linalg.matrix_rank(A) < active.sum():
        raise DegenerateInputError(
            "the lines do not determine the distortion parameters",
            advice="use lines of several orientations that reach the image periphery",
        )
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    p = np.zeros(6)
    p[active] = sol
    return BookDistortion(p, model.centre, model.rho, model.dv_variant)


def solve_lm(
    lines: np.ndarray,
    outer: Sequence[np.ndarray],
    model: BookDistortion,
    terms: str = "full",
    x0: np.ndarray | None = None,
) -> BookDistortion:
    """The book's Levenberg-Marquardt solve of ``sum F_ij^2`` for the same problem as
    :func:`solve_linear` (the residual evaluates the model itself, so it checks the algebra)."""
    active = _active(terms)
    pts = [model.normalise(p) for p in outer]

    def residual(x: np.ndarray) -> np.ndarray:
        p = np.zeros(6)
        p[active] = x
        m = BookDistortion(p, (0.0, 0.0), 1.0, model.dv_variant)
        out = [m.correct(q) @ l[:2] + l[2] for l, q in zip(lines, pts, strict=True) if len(q)]
        return np.concatenate(out)

    start = np.zeros(int(active.sum())) if x0 is None else np.asarray(x0, float)[active]
    res = least_squares(residual, start, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    p = np.zeros(6)
    p[active] = res.x
    return BookDistortion(p, model.centre, model.rho, model.dv_variant)


def _active(terms: str) -> np.ndarray:
    if terms not in TERMS:
        raise InputError(f"unknown distortion terms {terms!r}", advice=f"use one of {', '.join(TERMS)}")
    return np.array([n in TERMS[terms] for n in PARAM_NAMES])


@dataclass
class LineDistortionResult:
    """Output of :func:`fit_line_distortion`.

    model: the estimated :class:`BookDistortion`.
    rms_before_px, rms_after_px: plumb-line straightness of all points (central and outer).
    per_line_after_px: (L,) straightness per line after correction.
    history: ``(iteration, rms_after_px)`` of each round.
    lines: (L, 3) the final lines in pixel coordinates (``a^2 + b^2 = 1``).
    names: the observations' names.
    """

    model: BookDistortion
    rms_before_px: float
    rms_after_px: float
    per_line_before_px: np.ndarray
    per_line_after_px: np.ndarray
    history: list[tuple[int, float]] = field(default_factory=list)
    lines: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    names: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "distortion_model": self.model.to_dict(),
            "straightness_rms_px": {"before": self.rms_before_px, "after": self.rms_after_px},
            "lines": [
                {"name": n, "before_px": float(b), "after_px": float(a)}
                for n, b, a in zip(self.names, self.per_line_before_px, self.per_line_after_px, strict=True)
            ],
            "history": [{"iteration": i, "rms_px": r} for i, r in self.history],
        }


def fit_line_distortion(
    observations: Sequence[LineObservation],
    centre: tuple[float, float],
    rho: float,
    *,
    terms: str = "full",
    iterations: int = 5,
    solver: str = "linear",
    dv_variant: str = "standard",
) -> LineDistortionResult:
    """Estimate the book's distortion model from straight lines (3.5.2), optionally iterated.

    Parameters
    ----------
    observations: the lines (central and outer points, px), from one or more images.
    centre: distortion centre (px); the principal point if known, else the image centre.
    rho: coordinate scale (px), e.g. half the image width.
    terms: ``"full"`` (six parameters) or ``"radial"`` (k1, k2).
    iterations: 1 is the book's one pass (lines from the distorted central parts); more rounds
        correct all points, refit the central lines and re-solve.
    solver: ``"linear"`` (least squares) or ``"lm"`` (the book's Levenberg-Marquardt).
    dv_variant: ``"standard"`` or ``"as_printed"``.

    Raises :class:`DegenerateInputError` with advice if fewer than 3 usable lines, or lines that
    do not constrain the parameters, are given.
    """
    obs = [o for o in observations if len(o.central) >= 2 and len(o.outer) >= 1]
    if len(obs) < 3:
        raise DegenerateInputError(
            f"{len(obs)} usable straight lines, need at least 3 with central and outer points",
            advice="make the extended edges reach the image periphery; use the extended-edge pattern",
        )
    if solver not in ("linear", "lm"):
        raise InputError(f"unknown solver {solver!r}", advice="use 'linear' or 'lm'")
    model = BookDistortion(np.zeros(6), centre, rho, dv_variant)
    before, per_before = straightness([o.all_points() for o in obs])
    history = []
    for it in range(max(1, iterations)):
        central = [model.normalise(model.correct(o.central)) for o in obs]
        lines = np.array([g.fit_line(c) for c in central])
        solve = solve_linear if solver == "linear" else solve_lm
        new = solve(lines, [o.outer for o in obs], model, terms)
        after, _ = straightness([new.correct(o.all_points()) for o in obs])
        history.append((it + 1, after))
        done = np.abs(new.params - model.params).max() < 1e-12
        model = new
        if done:
            break
    after, per_after = straightness([model.correct(o.all_points()) for o in obs])
    px_lines = []
    for o in obs:
        px_lines.append(g.fit_line(model.correct(o.central)))
    return LineDistortionResult(
        model, before, after, per_before, per_after, history, np.array(px_lines), [o.name for o in obs]
    )


def undistortion_maps(model: BookDistortion, image_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Look-up tables for :func:`cv2.remap`: for every ideal output pixel, the real source pixel.

    Built once per camera (book 3.6: a look-up table makes the correction cheap), by the
    fixed-point inverse of (3.19). Returns ``(map_x, map_y)``, float32 (H, W).
    """
    w, h = image_size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    src = model.distort(np.stack([uu, vv], -1))
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


def undistort_image(image: np.ndarray, maps: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Resample ``image`` (H, W[, C]) through the look-up tables of :func:`undistortion_maps`
    (bicubic; pixels whose source lies outside the image are black)."""
    import cv2

    return cv2.remap(
        np.ascontiguousarray(image), maps[0], maps[1], cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT
    )


OPENCV_TERMS = {"radial": ("k1", "k2"), "full": ("k1", "k2", "p1", "p2"), "k1": ("k1",)}
_CV_NAMES = ("k1", "k2", "p1", "p2", "k3")


@dataclass
class OpenCVLineResult:
    """Output of :func:`fit_opencv_lines`: ``dist`` (5,) OpenCV ``(k1, k2, p1, p2, k3)`` for
    ``K``, and the straightness before and after (px), as in :class:`LineDistortionResult`."""

    K: np.ndarray
    dist: np.ndarray
    rms_before_px: float
    rms_after_px: float
    per_line_after_px: np.ndarray
    n_evaluations: int = 0


def fit_opencv_lines(
    observations: Sequence[LineObservation],
    K: np.ndarray,
    image_size: tuple[int, int],
    *,
    terms: str = "full",
) -> OpenCVLineResult:
    """Plumb-line estimate of OpenCV's distortion for ``K`` from straight lines (all points).

    Minimises, by Levenberg-Marquardt, the distances of the corrected points
    ``CameraModel(K, dist).undistort_pixels(m)`` to each line's own total-least-squares line
    (the lines are eliminated: variable projection). This is the fixed point of the book's
    "correct, refit, re-solve" iteration, reached in a few steps. ``terms``: ``"k1"``,
    ``"radial"`` (k1, k2) or ``"full"`` (k1, k2, p1, p2). Lines fix only ``k / f^2``; ``K``'s
    focal lengths (from a calibration) set the scale of ``k``.
    """
    from ..models.camera import CameraModel

    check_shape(K, (3, 3), "K")
    if terms not in OPENCV_TERMS:
        raise InputError(f"unknown terms {terms!r}", advice=f"use one of {', '.join(OPENCV_TERMS)}")
    obs = [o.all_points() for o in observations if len(o.central) + len(o.outer) >= 3]
    if len(obs) < 3:
        raise DegenerateInputError(
            f"{len(obs)} usable straight lines, need at least 3",
            advice="make the extended edges reach the image periphery; use the extended-edge pattern",
        )
    active = np.array([n in OPENCV_TERMS[terms] for n in _CV_NAMES])

    def camera(x: np.ndarray) -> CameraModel:
        d = np.zeros(5)
        d[active] = x
        return CameraModel(K, d, image_size)

    def residual(x: np.ndarray) -> np.ndarray:
        cam = camera(x)
        out = []
        for pts in obs:
            c = cam.undistort_pixels(pts)
            if not np.all(np.isfinite(c)):
                return np.full(sum(map(len, obs)), 1e3)
            out.append(g.point_line_distance(c, g.fit_line(c)))
        return np.concatenate(out)

    before, _ = straightness(obs)
    res = least_squares(residual, np.zeros(int(active.sum())), method="lm", xtol=1e-12, ftol=1e-12)
    cam = camera(res.x)
    after, per_after = straightness([cam.undistort_pixels(p) for p in obs])
    return OpenCVLineResult(np.asarray(K, float), cam.dist.copy(), before, after, per_after, int(res.nfev))


def book_to_opencv(
    model: BookDistortion, K: np.ndarray, image_size: tuple[int, int], terms: str = "full"
) -> tuple[np.ndarray, float]:
    """OpenCV ``dist`` (5,) for ``K`` whose correction best matches ``model`` over the image.

    Least squares over a 40 x 30 grid of real pixels of ``|undistort_cv(m) - model.correct(m)|``.
    Returns ``(dist, rms_px)``, the RMS mismatch in pixels (how well the two models agree).
    """
    from ..models.camera import CameraModel

    w, h = image_size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, 40), np.linspace(0, h - 1, 30))
    m = np.c_[uu.ravel(), vv.ravel()]
    target = model.correct(m)
    active = np.array([n in OPENCV_TERMS[terms] for n in _CV_NAMES])

    def residual(x: np.ndarray) -> np.ndarray:
        d = np.zeros(5)
        d[active] = x
        diff = CameraModel(K, d, image_size).undistort_pixels(m) - target
        return np.nan_to_num(diff.ravel(), nan=1e3)

    res = least_squares(residual, np.zeros(int(active.sum())), method="lm")
    d = np.zeros(5)
    d[active] = res.x
    return d, float(np.sqrt(np.mean(res.fun**2)))


@dataclass
class LinesCalibration:
    """Line-based distortion of one camera (``labtool calibrate lines``), from all views' lines.

    book: the book's model fit (3.5.2, iterated refit). opencv: the OpenCV-model plumb-line fit
    for ``K`` (None without ``K``). views: per-image audit (lines found or why not).
    """

    image_size: tuple[int, int]
    book: LineDistortionResult
    opencv: OpenCVLineResult | None
    views: list
    K: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-ready summary; ``K``/``dist`` (OpenCV, for ``labtool undistort``) are null without K."""
        cv = self.opencv
        rms = cv.rms_after_px if cv is not None else self.book.rms_after_px
        out = {
            "method": "lines",
            "image_size": list(self.image_size),
            "K": None if self.K is None else np.asarray(self.K).tolist(),
            "dist": None if cv is None else cv.dist.tolist(),
            "rms_px": rms,
            "std": {},
            "views": [v.to_dict() for v in self.views],
            **self.book.to_dict(),
        }
        out["straightness_rms_px"]["after_opencv"] = None if cv is None else cv.rms_after_px
        return out


def calibrate_lines(
    per_view: Sequence[tuple[str, list[LineObservation] | None, str]],
    image_size: tuple[int, int],
    *,
    K: np.ndarray | None = None,
    centre: tuple[float, float] | None = None,
    rho: float | None = None,
    terms: str = "full",
    iterations: int = 5,
    dv_variant: str = "standard",
    opencv_terms: str = "radial",
) -> LinesCalibration:
    """Both line fits over all views' lines: the book's model about ``centre`` (default: K's
    principal point, else the image centre) with scale ``rho`` (default half the image width),
    and, given ``K``, OpenCV's model. ``per_view``: ``(name, lines or None, reason)``.

    Raises :class:`DegenerateInputError` (via the fits) when too few lines are usable.
    """
    from .views import ViewReport

    w, h = image_size
    if centre is None:
        centre = (float(K[0, 2]), float(K[1, 2])) if K is not None else ((w - 1) / 2, (h - 1) / 2)
    views, obs = [], []
    for name, lines, reason in per_view:
        views.append(
            ViewReport(
                name, lines is not None, reason, n_points=sum(len(o.all_points()) for o in lines or [])
            )
        )
        obs.extend(lines or [])
    book = fit_line_distortion(
        obs, centre, rho or w / 2, terms=terms, iterations=iterations, dv_variant=dv_variant
    )
    cv = fit_opencv_lines(obs, K, image_size, terms=opencv_terms) if K is not None else None
    for v in views:
        if v.used:
            names = [n for n in book.names if n.startswith(v.name)]
            after = [a for n, a in zip(book.names, book.per_line_after_px, strict=True) if n in names]
            v.rms_px = float(np.sqrt(np.nanmean(np.square(after)))) if after else None
    return LinesCalibration(image_size, book, cv, views, None if K is None else np.asarray(K, float))
