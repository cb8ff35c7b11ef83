"""Display pose from image features: mirror plane, PnP of the virtual display, reflection.

This is Algorithm 1 of Fu, Zhao, Xia & Liu (spec display-mirror-calibration §5) on measured
features; :mod:`labtool.mirror.annular` extracts the features from the captured frames.
All inputs are raw image pixels of ``camera`` (distorted); they are undistorted first.
``X_cam = R X_display + T`` (mm), the display frame as in :mod:`labtool.mirror.pnp`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..geometry.conics import ellipse_parameters, is_ellipse, sample_ellipse
from ..geometry.lines import fit_line
from ..geometry.rotations import R_from_rvec, rvec_from_R
from ..models.camera import CameraModel
from .errors import NotAnEllipse, PoseAngleTooLarge, RimMismatch
from .plane import (
    TAU_ORTH,
    TAU_SEP,
    PlaneCandidate,
    RefinedPlane,
    circle_pose_candidates,
    disambiguate,
    fit_rim_conic,
    refine_plane,
)
from .pnp import check_reflection, planar_pnp, reflect_pose, virtual_pose


@dataclass(frozen=True)
class SolveOptions:
    """Settings of the solver (defaults from the spec).

    refine: ``"both"`` rims (default), ``"inner"`` (the paper's wording) or ``None``.
    tau_orth, tau_sep: the disambiguation thresholds (§5.3).
    pairs: indices of lines declared orthogonal (default: the two lines, or automatic pairing
        for more lines; see :func:`labtool.mirror.plane.disambiguate`).
    max_pose_angle_deg: above it :class:`PoseAngleTooLarge` is raised (the paper's 60 degrees).
    min_correspondences: fewer raise :class:`InsufficientCorrespondences`.
    index_base: 0 (pixel (m, n) at (m p, n p)) or 1 (the paper's Eq. 38 literally).
    """

    refine: str | None = "both"
    tau_orth: float = TAU_ORTH
    tau_sep: float = TAU_SEP
    pairs: tuple[tuple[int, int], ...] | None = None
    max_pose_angle_deg: float = 60.0
    min_correspondences: int = 50
    index_base: int = 0


@dataclass
class MirrorPlane:
    """The estimated mirror plane.

    n: unit normal (3,) away from the camera; C: rim centre (3,) mm; d = n . C (mm).
    candidates: both closed-form candidates from the outer rim; kappas: their orthogonality
    measures; chosen: the index of the chosen one. pose_angle_deg: arccos |n_z|.
    refinement: the :class:`RefinedPlane` (residual and covariance).
    E_outer, E_inner: the rim conics (undistorted pixels).
    """

    n: np.ndarray
    C: np.ndarray
    d: float
    candidates: list[PlaneCandidate]
    kappas: tuple[float, ...]
    chosen: int
    pose_angle_deg: float
    refinement: RefinedPlane
    E_outer: np.ndarray
    E_inner: np.ndarray


def _undistort(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv, float).reshape(-1, 2)
    return camera.undistort_pixels(uv) if np.any(camera.dist) else uv.copy()


def _as_lines(camera: CameraModel, lines: list[np.ndarray] | np.ndarray) -> np.ndarray:
    """Homogeneous undistorted lines (L, 3) from point sets (each (M, 2) px) or given (L, 3) lines."""
    if isinstance(lines, np.ndarray) and lines.ndim == 2 and lines.shape[1] == 3:
        return lines.astype(float)
    return np.array([fit_line(_undistort(camera, p)) for p in lines])


def check_rims(E_outer: np.ndarray, E_inner: np.ndarray) -> None:
    """Raise :class:`RimMismatch` unless the inner ellipse lies inside the outer one with centres
    closer than half the inner minor semi-axis (spec §5.1)."""
    for E in (E_outer, E_inner):
        if not is_ellipse(E):
            raise NotAnEllipse("a rim conic is not an ellipse", advice="check the rim detection")
    c1, a1, b1, _ = ellipse_parameters(E_outer)
    c2, a2, b2, _ = ellipse_parameters(E_inner)
    if a2 * b2 >= a1 * b1:
        raise RimMismatch("the inner rim is not smaller than the outer rim", advice="check the radii order")
    t = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    inner_pts = sample_ellipse(E_inner, t)
    m = np.c_[inner_pts, np.ones(len(t))]
    if np.any(np.einsum("ij,jk,ik->i", m, E_outer, m) >= 0):
        raise RimMismatch(
            "the inner rim ellipse is not inside the outer one", advice="check the rim detection"
        )
    if np.linalg.norm(c1 - c2) >= 0.5 * b2:
        raise RimMismatch(
            f"the rim centres are {np.linalg.norm(c1 - c2):.1f} px apart (limit {0.5 * b2:.1f} px)",
            advice="the two ellipses are not the rims of one annulus; check the detection",
        )


def estimate_mirror_plane(
    camera: CameraModel,
    outer_px: np.ndarray,
    inner_px: np.ndarray,
    lines: list[np.ndarray] | np.ndarray,
    radii: tuple[float, float],
    options: SolveOptions = SolveOptions(),
) -> MirrorPlane:
    """The mirror plane from rim edge points (M, 2) px and the board's lines (§5.1-5.4).

    ``lines`` is a list of edge-point arrays, one per printed line, or homogeneous undistorted
    image lines (L, 3). Raises the typed errors of :mod:`labtool.mirror.errors`.
    """
    K = camera.K
    po, pi = _undistort(camera, outer_px), _undistort(camera, inner_px)
    if len(po) < 5 or len(pi) < 5:
        raise NotAnEllipse("a rim has fewer than 5 edge points", advice="check the rim detection")
    E1, E2 = fit_rim_conic(po), fit_rim_conic(pi)
    check_rims(E1, E2)
    cands = circle_pose_candidates(E1, K, radii[0])
    L = _as_lines(camera, lines)
    pairs = list(options.pairs) if options.pairs is not None else None
    if len(cands) > 1:
        dis = disambiguate(K, cands, L, pairs, tau_orth=options.tau_orth, tau_sep=options.tau_sep)
        chosen, kappas = dis.index, dis.kappas
    else:
        chosen, kappas = 0, (0.0,)
    ref = refine_plane(K, cands[chosen], radii, outer_points=po, inner_points=pi, mode=options.refine)
    angle = float(np.degrees(np.arccos(min(abs(ref.n[2]), 1.0))))
    if angle > options.max_pose_angle_deg:
        raise PoseAngleTooLarge(
            f"the mirror pose angle is {angle:.1f} deg (limit {options.max_pose_angle_deg:.0f} deg)",
            advice="tilt the mirror towards the camera: between 20 and 60 degrees from the optical axis",
        )
    if angle < 10.0:
        warnings.warn(
            f"mirror pose angle {angle:.1f} deg < 10 deg: the normal is ill-conditioned", stacklevel=2
        )
    return MirrorPlane(ref.n, ref.C, ref.d, cands, kappas, chosen, angle, ref, E1, E2)


@dataclass
class DisplayMirrorResult:
    """The display pose through the mirror, with diagnostics.

    R, T: display to camera, ``X_cam = R X_display + T`` (mm); rvec: rotation vector (rad).
    plane: the :class:`MirrorPlane`. R_virtual, T_virtual: the improper virtual-display pose.
    rms_px: full-model reprojection RMS over the inlier correspondences.
    n_correspondences: inliers used; n_outliers: rejected; n_decoded_pixels: camera pixels decoded.
    std: one-sigma uncertainties: ``rvec_rad`` (3,), ``T_mm`` (3,), ``normal_deg``,
    ``distance_mm`` (first order, from the residual scales of the rim fit and the PnP).
    """

    R: np.ndarray
    T: np.ndarray
    rvec: np.ndarray
    plane: MirrorPlane
    R_virtual: np.ndarray
    T_virtual: np.ndarray
    rms_px: float
    n_correspondences: int
    n_outliers: int
    n_decoded_pixels: int = 0
    std: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready report (mm; degrees in ``*_deg`` keys)."""
        p = self.plane
        out = {
            "R": self.R.tolist(),
            "T": self.T.tolist(),
            "rvec": self.rvec.tolist(),
            "mirror_normal": p.n.tolist(),
            "mirror_centre": p.C.tolist(),
            "mirror_distance_mm": p.d,
            "pose_angle_deg": p.pose_angle_deg,
            "rms_px": self.rms_px,
            "n_correspondences": self.n_correspondences,
            "n_outliers": self.n_outliers,
            "n_decoded_pixels": self.n_decoded_pixels,
            "rim_residual_px": p.refinement.rms_px,
            "candidates": [
                {"normal": c.n.tolist(), "centre": c.C.tolist(), "kappa": k}
                for c, k in zip(p.candidates, p.kappas, strict=True)
            ],
            "chosen_candidate": p.chosen,
            "R_virtual": self.R_virtual.tolist(),
            "T_virtual": self.T_virtual.tolist(),
            "std": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.std.items()},
        }
        out.update(self.extra)
        return out


def _pose_from(rt: np.ndarray, nC: np.ndarray) -> np.ndarray:
    """(rvec, T) (6,) of the real display from the PnP pose ``rt`` and the plane ``nC``."""
    n = nC[:3] / np.linalg.norm(nC[:3])
    R_v, T_v = virtual_pose(R_from_rvec(rt[:3]), rt[3:])
    R, T = reflect_pose(R_v, T_v, n, float(n @ nC[3:]))
    return np.r_[rvec_from_R(R), T]


def _uncertainty(rt: np.ndarray, cov_rt: np.ndarray, plane: MirrorPlane) -> dict:
    """First-order propagation of the PnP and mirror covariances to the display pose."""
    x = np.r_[rt, plane.n, plane.C]
    cov = np.zeros((12, 12))
    cov[:6, :6] = cov_rt
    cov[6:, 6:] = plane.refinement.cov
    f0 = _pose_from(rt, x[6:])
    J = np.zeros((6, 12))
    for k in range(12):
        h = 1e-6 * max(1.0, abs(x[k]))
        xp = x.copy()
        xp[k] += h
        f = _pose_from(xp[:6], xp[6:])
        df = f - f0
        J[:, k] = df / h
    C = J @ cov @ J.T
    cn = plane.refinement.cov
    var_d = (
        plane.n @ cn[3:, 3:] @ plane.n + plane.C @ cn[:3, :3] @ plane.C + 2 * plane.n @ cn[:3, 3:] @ plane.C
    )
    return {
        "rvec_rad": np.sqrt(np.maximum(np.diag(C)[:3], 0)),
        "T_mm": np.sqrt(np.maximum(np.diag(C)[3:], 0)),
        "normal_deg": float(np.degrees(np.sqrt(max(np.trace(cn[:3, :3]), 0.0)))),
        "distance_mm": float(np.sqrt(max(var_d, 0.0))),
    }


def solve_from_features(
    camera: CameraModel,
    outer_px: np.ndarray | None,
    inner_px: np.ndarray | None,
    lines: list[np.ndarray] | np.ndarray | None,
    display_px: np.ndarray,
    image_px: np.ndarray,
    radii: tuple[float, float],
    pitch_mm: float,
    options: SolveOptions = SolveOptions(),
    *,
    plane: MirrorPlane | None = None,
) -> DisplayMirrorResult:
    """Algorithm 1 on measured features.

    Parameters
    ----------
    camera : the calibrated camera; all pixel inputs are its raw (distorted) pixels.
    outer_px, inner_px : rim edge points (M, 2) px.
    lines : edge points of each printed line (list of (M, 2) px) or undistorted lines (L, 3).
    display_px : (N, 2) display pixel coordinates (m, n), 0-based, may be fractional.
    image_px : (N, 2) where they are seen in the mirror, px.
    radii : ``(outer, inner)`` mm. pitch_mm : display pixel pitch.
    plane : a mirror plane already estimated (skips :func:`estimate_mirror_plane`; the rim and
        line inputs may then be None).
    """
    if plane is None:
        if outer_px is None or inner_px is None or lines is None:
            raise InputError("solve_from_features needs the rims and lines or a plane")
        plane = estimate_mirror_plane(camera, outer_px, inner_px, lines, radii, options)
    K = camera.K
    xy = (np.asarray(display_px, float) + options.index_base) * pitch_mm
    uv = _undistort(camera, image_px)
    pose = planar_pnp(K, xy, uv, min_points=options.min_correspondences)
    R_v, T_v = virtual_pose(pose.R, pose.t)
    R, T = reflect_pose(R_v, T_v, plane.n, plane.d)
    X = np.c_[xy[pose.inliers], np.zeros(int(pose.inliers.sum()))]
    rms = check_reflection(K, R, T, plane.n, plane.C, plane.d, X, uv[pose.inliers], pose.rms_px)
    std = _uncertainty(np.r_[rvec_from_R(pose.R), pose.t], pose.cov, plane)
    return DisplayMirrorResult(
        R,
        T,
        rvec_from_R(R),
        plane,
        R_v,
        T_v,
        rms,
        int(pose.inliers.sum()),
        int((~pose.inliers).sum()),
        std=std,
    )
