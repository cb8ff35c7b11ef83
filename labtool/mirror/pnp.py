"""PnP of the (left-handed) virtual display and reflection to the real display pose.

Frames: the display frame has its origin at the top-left pixel, x along the columns, y along the
rows and z = x cross y into the screen; pixel (m, n) sits at (m p, n p, 0) mm. The camera frame
is x right, y down, z forward. ``X_cam = R X_display + T`` (mm). Image points are undistorted
pinhole pixels of ``K``.

The mirror image of the display is left-handed: its true pose ``R_v = H R`` is improper
(det = -1). A planar PnP returns a proper ``R~`` with the same first two columns and identical
projections of the ``z = 0`` points, so ``R_v = R~ diag(1, 1, -1)`` (spec §5.6). The real pose is
``R = H R_v``, ``T = H T_v + 2 d n`` with ``H = I - 2 n n^T`` and ``d = n . C`` (Eqs. 39-40, §5.7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import DegenerateInputError
from ..geometry.homography import homography_dlt
from ..geometry.rotations import R_from_rvec, nearest_rotation, rvec_from_R
from .errors import InconsistentGeometry, InsufficientCorrespondences, PnPFailed

FLIP_Z = np.diag([1.0, 1.0, -1.0])


@dataclass
class PlanarPose:
    """A proper pose of a planar target from :func:`planar_pnp`.

    R, t: ``x_cam = R (x, y, 0) + t`` (mm); rms_px: reprojection RMS over the inliers;
    inliers: (N,) bool; cov: (6, 6) covariance of ``(rvec, t)`` (rad, mm).
    """

    R: np.ndarray
    t: np.ndarray
    rms_px: float
    inliers: np.ndarray
    cov: np.ndarray


def project_pinhole(K: np.ndarray, X_cam: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3) under the pinhole ``K``."""
    x = X_cam @ K.T
    return x[:, :2] / x[:, 2:]


def homography(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """``H_dst_src`` (3, 3) by the normalised DLT (:func:`labtool.geometry.homography_dlt`);
    raises :class:`PnPFailed` if the correspondences are degenerate."""
    try:
        return homography_dlt(src, dst)
    except DegenerateInputError as exc:
        raise PnPFailed(f"the display-to-image homography is degenerate: {exc.message}") from None


def _check_spread(xy: np.ndarray, min_points: int) -> None:
    if len(xy) < min_points:
        raise InsufficientCorrespondences(
            f"only {len(xy)} display-camera correspondences (need {min_points})",
            advice="show more of the display in the mirror: tilt the mirror or the display",
        )
    d = xy - xy.mean(0)
    ev = np.linalg.eigvalsh(d.T @ d)  # ascending: the squared singular values
    if ev[0] <= (0.02**2) * ev[1]:
        raise InsufficientCorrespondences(
            "the decoded display pixels are nearly collinear",
            advice="show a wider part of the display in the mirror",
        )


def planar_pnp(
    K: np.ndarray,
    xy_mm: np.ndarray,
    uv: np.ndarray,
    *,
    min_points: int = 50,
    outlier_px: float = 3.0,
) -> PlanarPose:
    """Pose of the plane points ``xy_mm`` (N, 2) seen at undistorted pixels ``uv`` (N, 2).

    Normalised-DLT homography, ``B = K^-1 H`` scaled to ``|b1| = 1`` with ``t_z > 0``,
    ``R = polar([b1, b2, b1 x b2])``, then Levenberg-Marquardt on the reprojection error; points
    with residual above ``max(outlier_px, 3 sigma)`` (sigma from the median absolute residual)
    are dropped and the pose refitted once (Gray-code MSB flips give large outliers).

    Raises :class:`InsufficientCorrespondences` (too few or collinear points) and
    :class:`PnPFailed` (degenerate homography, points behind the camera).
    """
    from scipy.optimize import least_squares

    xy = np.asarray(xy_mm, float)
    uv = np.asarray(uv, float)
    _check_spread(xy, min_points)
    try:
        Hm = homography(xy, uv)
    except DegenerateInputError as exc:
        raise PnPFailed(f"the display-to-image homography is degenerate: {exc}") from exc
    B = np.linalg.solve(K, Hm)
    scale = 2.0 / (np.linalg.norm(B[:, 0]) + np.linalg.norm(B[:, 1]))
    B *= scale
    if B[2, 2] < 0:
        B = -B
    R0 = nearest_rotation(np.column_stack([B[:, 0], B[:, 1], np.cross(B[:, 0], B[:, 1])]))
    P = np.c_[xy, np.zeros(len(xy))]

    def residuals(p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        Xc = P[idx] @ R_from_rvec(p[:3]).T + p[3:]
        return (project_pinhole(K, Xc) - uv[idx]).ravel()

    inl = np.ones(len(xy), bool)
    p = np.r_[rvec_from_R(R0), B[:, 2]]
    for it in range(2):
        res = least_squares(residuals, p, args=(np.flatnonzero(inl),), method="lm", xtol=1e-14, ftol=1e-14)
        p = res.x
        if it == 1:
            break
        r = np.linalg.norm((residuals(p, np.arange(len(xy)))).reshape(-1, 2), axis=1)
        # per-axis Gaussian sigma from the Rayleigh median of the residual norms; sqrt(2) sigma is
        # the RMS residual norm
        sigma = np.median(r) / np.sqrt(np.log(4.0))
        keep = r <= max(outlier_px, 3.0 * np.sqrt(2.0) * sigma)
        if keep.all():
            break
        inl = keep
        _check_spread(xy[inl], min_points)
    R = R_from_rvec(p[:3])
    t = p[3:]
    Xc = P[inl] @ R.T + t
    if np.any(Xc[:, 2] <= 0):
        raise PnPFailed("the PnP solution puts display points behind the camera")
    r = res.fun
    dof = max(len(r) - 6, 1)
    try:
        cov = float(r @ r) / dof * np.linalg.inv(res.jac.T @ res.jac)
    except np.linalg.LinAlgError:
        cov = np.full((6, 6), np.nan)
    return PlanarPose(R, t, float(np.sqrt(np.mean(r**2) * 2)), inl, cov)


def householder(n: np.ndarray) -> np.ndarray:
    """``H = I - 2 n n^T`` (3, 3) for a unit ``n``."""
    n = np.asarray(n, float)
    return np.eye(3) - 2.0 * np.outer(n, n)


def virtual_pose(pose_R: np.ndarray, pose_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The improper virtual-display pose ``(R_v, T_v)`` from a proper planar PnP pose:
    ``R_v = R~ diag(1, 1, -1)``, ``T_v = t``."""
    return np.asarray(pose_R, float) @ FLIP_Z, np.asarray(pose_t, float).copy()


def reflect_pose(R_v: np.ndarray, T_v: np.ndarray, n: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """The real display pose from the virtual one across the plane ``n . X = d`` (Eqs. 39-40).

    ``R = H R_v``, ``T = H T_v + 2 d n``. The formulas are invariant under ``(n, d) -> (-n, -d)``.
    Raises :class:`InconsistentGeometry` unless ``det R = +1`` (an unflipped PnP rotation).
    """
    n = np.asarray(n, float)
    H = householder(n)
    R = H @ np.asarray(R_v, float)
    T = H @ np.asarray(T_v, float) + 2.0 * d * n
    if abs(np.linalg.det(R) - 1.0) > 1e-6:
        raise InconsistentGeometry(
            f"the reflected display rotation has det {np.linalg.det(R):+.3f}, not +1",
            advice="this is a handedness bug: the virtual rotation must be improper",
        )
    return R, T


def project_through_mirror(
    K: np.ndarray, R: np.ndarray, T: np.ndarray, n: np.ndarray, d: float, X_display: np.ndarray
) -> np.ndarray:
    """Pixels (N, 2) of display points (N, 3) seen in the mirror: ``x ~ K (H (R X + T) + 2 d n)``."""
    n = np.asarray(n, float)
    Xr = np.asarray(X_display, float) @ np.asarray(R).T + T
    Xv = Xr @ householder(n).T + 2.0 * d * n
    return project_pinhole(K, Xv)


def check_reflection(
    K: np.ndarray,
    R: np.ndarray,
    T: np.ndarray,
    n: np.ndarray,
    C: np.ndarray,
    d: float,
    X_display: np.ndarray,
    uv: np.ndarray,
    pnp_rms_px: float,
) -> float:
    """The consistency checks of spec §5.7; returns the full-model reprojection RMS (px).

    - ``d = n . C`` to 1e-9 |d|;
    - the real display points lie on the camera side of the mirror (``n . X - d < 0``);
    - the full-model reprojection RMS equals the PnP RMS to 1e-6 px (catches a sign error in
      Eq. 40, which the camera-side test alone does not).

    Raises :class:`InconsistentGeometry` on failure.
    """
    n = np.asarray(n, float)
    if abs(n @ np.asarray(C, float) - d) > 1e-9 * max(abs(d), 1.0):
        raise InconsistentGeometry(f"mirror offset d = {d:.6f} mm does not equal n.C = {n @ C:.6f} mm")
    Xr = np.asarray(X_display, float) @ np.asarray(R).T + T
    if np.any(Xr @ n - d >= 0):
        raise InconsistentGeometry(
            "the reflected display lies behind the mirror",
            advice="the mirror normal must point away from the camera with d = n.C > 0",
        )
    r = project_through_mirror(K, R, T, n, d, X_display) - uv
    rms = float(np.sqrt(np.mean(np.sum(r * r, axis=1))))
    if abs(rms - pnp_rms_px) > 1e-6 + 1e-6 * pnp_rms_px:
        raise InconsistentGeometry(
            f"the full-model reprojection RMS {rms:.6f} px differs from the PnP RMS {pnp_rms_px:.6f} px",
            advice="this is a sign error in the reflection (Eq. 40)",
        )
    return rms
