"""Rotations and rigid poses. ``x_cam = R @ X_world + t`` throughout."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .._checks import check_shape


def R_from_rvec(rvec: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) from a rotation vector (3,) (axis times angle, rad)."""
    check_shape(rvec, (3,), "rvec")
    return Rotation.from_rotvec(np.asarray(rvec, float)).as_matrix()


def rvec_from_R(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) from a rotation matrix. Uses scipy, which keeps tiny angles that
    ``cv2.Rodrigues`` rounds to zero (see notes/stack.md)."""
    check_shape(R, (3, 3), "R")
    return Rotation.from_matrix(np.asarray(R, float)).as_rotvec()


def nearest_rotation(M: np.ndarray) -> np.ndarray:
    """The rotation closest to ``M`` (3, 3) in Frobenius norm (SVD, det = +1)."""
    check_shape(M, (3, 3), "M")
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle`` (rad) about ``axis`` (3,), right-hand rule."""
    a = np.asarray(axis, float)
    return R_from_rvec(a / np.linalg.norm(a) * angle)


def look_at(
    camera_centre: np.ndarray, target: np.ndarray, roll: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera pose ``(R, t)`` of a camera at ``camera_centre`` looking at ``target``.

    The camera z axis points at the target; x is horizontal in the world (``world_z x z``) or
    along world x when looking straight down; ``roll`` (rad) then rotates about the optical axis.
    Follows spec 0.7 of the static-calibration spec.
    """
    check_shape(camera_centre, (3,), "camera_centre")
    check_shape(target, (3,), "target")
    C = np.asarray(camera_centre, float)
    z = np.asarray(target, float) - C
    z /= np.linalg.norm(z)
    a = np.array([0.0, 0.0, 1.0]) if abs(z[2]) <= 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R0 = np.vstack([x, y, z])
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    R = Rz @ R0
    return R, -R @ C


def angle_between_rotations(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle (rad) of the relative rotation ``R1^T R2`` (accurate near 0 and pi as well)."""
    check_shape(R1, (3, 3), "R1")
    check_shape(R2, (3, 3), "R2")
    return float(np.linalg.norm(Rotation.from_matrix(R1.T @ R2).as_rotvec()))
