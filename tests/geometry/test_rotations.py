"""labtool.geometry.rotations: rotation vectors, projection onto SO(3), look-at poses (spec 0.7)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labtool import geometry as g
from labtool.errors import ShapeError

TOL = {
    "orthonormal": 1e-14,  # |R^T R - I|, |det R - 1|
    "rvec_round_trip": 1e-12,  # |rvec_from_R(R_from_rvec(r)) - r| (rad), |angle| < pi - 0.1
    "tiny_angle_rel": 1e-6,  # a 1e-9 rad rotation survives the round trip (relative)
    "vs_cv2": 1e-12,  # R_from_rvec vs cv2.Rodrigues
    "pose_exact": 1e-12,  # look_at vs the spec 0.7 construction
    "angle": 1e-9,  # angle_between_rotations (rad), angles away from 0 and pi
    "angle_ends": 3e-8,  # ... near 0 and pi, where arccos loses half the digits (sqrt(eps))
}

SETTINGS = settings(deadline=None, max_examples=60, derandomize=True, database=None)


def _is_rotation(R) -> bool:
    return (np.abs(R.T @ R - np.eye(3)).max() < TOL["orthonormal"] * 10
            and abs(np.linalg.det(R) - 1) < TOL["orthonormal"] * 10)


def _spec_pose(C, T, psi):
    """Spec 0.7 camera frame written out independently of the library."""
    z = (T - C) / np.linalg.norm(T - C)
    a = np.array([0.0, 0.0, 1.0]) if abs(z[2]) <= 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R0 = np.vstack([x, y, z])
    Rz = np.array([[np.cos(psi), -np.sin(psi), 0], [np.sin(psi), np.cos(psi), 0], [0, 0, 1.0]])
    R = Rz @ R0
    return R, -R @ C


# -- shapes -----------------------------------------------------------------------------------


def test_output_shapes():
    R = g.R_from_rvec(np.array([0.1, 0.2, 0.3]))
    assert R.shape == (3, 3)
    assert g.rvec_from_R(R).shape == (3,)
    assert g.nearest_rotation(R + 0.01).shape == (3, 3)
    assert g.rotation_about(np.array([0, 0, 1.0]), 0.3).shape == (3, 3)
    Rl, t = g.look_at(np.array([1.0, 2, 10]), np.zeros(3))
    assert Rl.shape == (3, 3)
    assert t.shape == (3,)
    assert isinstance(g.angle_between_rotations(R, Rl), float)


@pytest.mark.parametrize(
    ("func", "args"),
    [
        ("R_from_rvec", (np.ones(4),)),  # scipy ValueError
        ("nearest_rotation", (np.eye(2),)),  # silently returns a 2x2 "rotation"
        ("angle_between_rotations", (np.eye(2), np.eye(2))),  # silently returns a number
        ("look_at", (np.ones(2), np.zeros(2))),
    ],
)
def test_shape_guards(func, args):
    with pytest.raises(ShapeError):
        getattr(g, func)(*args)


# -- rotation vectors ---------------------------------------------------------------------------


@SETTINGS
@given(
    axis=st.tuples(*[st.floats(-1, 1)] * 3).filter(lambda a: np.linalg.norm(a) > 0.1),
    angle=st.floats(-np.pi + 0.1, np.pi - 0.1),
)
def test_rvec_round_trip(axis, angle):
    r = np.array(axis) / np.linalg.norm(axis) * angle
    R = g.R_from_rvec(r)
    assert _is_rotation(R)
    r2 = g.rvec_from_R(R)
    assert np.abs(r2 - r).max() < TOL["rvec_round_trip"]
    assert np.abs(R - cv2.Rodrigues(r)[0]).max() < TOL["vs_cv2"]
    assert np.abs(g.R_from_rvec(r2) - R).max() < TOL["rvec_round_trip"]


def test_tiny_angle_preserved():
    r = np.array([1e-9, -2e-9, 0.5e-9])
    r2 = g.rvec_from_R(g.R_from_rvec(r))
    assert np.abs(r2 - r).max() < TOL["tiny_angle_rel"] * np.linalg.norm(r)


def test_rotation_about_right_hand_rule():
    R = g.rotation_about(np.array([0.0, 0.0, 2.0]), np.pi / 2)  # axis need not be unit
    assert np.abs(R @ [1.0, 0, 0] - [0, 1.0, 0]).max() < 1e-15
    R = g.rotation_about(np.array([1.0, 0.0, 0.0]), np.pi / 2)
    assert np.abs(R @ [0, 1.0, 0] - [0, 0, 1.0]).max() < 1e-15
    assert g.angle_between_rotations(np.eye(3), g.rotation_about(np.array([1.0, 2, 3]), 0.7)) == \
        pytest.approx(0.7, abs=TOL["angle"])


def test_nearest_rotation():
    rng = np.random.default_rng(0)
    R = g.R_from_rvec(np.array([0.3, -1.2, 0.8]))
    assert np.abs(g.nearest_rotation(R) - R).max() < 1e-14
    assert np.abs(g.nearest_rotation(3.0 * R) - R).max() < 1e-14  # scale removed
    noisy = R + 1e-3 * rng.normal(size=(3, 3))
    Rn = g.nearest_rotation(noisy)
    assert _is_rotation(Rn)
    assert g.angle_between_rotations(Rn, R) < 3e-3
    # a reflection is mapped to a proper rotation
    Rr = g.nearest_rotation(R @ np.diag([1.0, 1.0, -1.0]))
    assert np.linalg.det(Rr) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("angle", [0.0, 1e-4, 0.5, 3.0, np.pi])
def test_angle_between_rotations(angle):
    A = g.R_from_rvec(np.array([0.2, 0.1, -0.4]))
    B = A @ g.rotation_about(np.array([0.3, -1.0, 0.2]), angle)
    tol = TOL["angle"] if 1e-3 < angle < np.pi - 1e-3 else TOL["angle_ends"]
    assert g.angle_between_rotations(A, B) == pytest.approx(angle, abs=tol)
    assert g.angle_between_rotations(B, A) == pytest.approx(g.angle_between_rotations(A, B), abs=1e-12)


# -- look_at (spec 0.7) -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_look_at_matches_spec_protocol(seed):
    rng = np.random.default_rng(seed)
    th = np.radians(rng.uniform(20, 60))
    ph = rng.uniform(0, 2 * np.pi)
    C = rng.uniform(8, 12) * np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    T = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0])
    psi = rng.uniform(0, 2 * np.pi)
    R, t = g.look_at(C, T, psi)
    Rs, ts = _spec_pose(C, T, psi)
    assert np.abs(R - Rs).max() < TOL["pose_exact"]
    assert np.abs(t - ts).max() < TOL["pose_exact"] * 10
    assert _is_rotation(R)
    # the target is on the optical axis, in front of the camera
    Tc = R @ T + t
    assert np.abs(Tc[:2]).max() < 1e-12
    assert Tc[2] == pytest.approx(np.linalg.norm(T - C))
    # the camera centre maps to the origin; the printed side (+Z) faces the camera (conventions)
    assert np.abs(R @ C + t).max() < 1e-12
    assert R[:, 2] @ t < 0


def test_look_at_straight_down_branch():
    """|z3| > 0.9 switches the helper axis to world x (spec 0.7); still a valid pose."""
    C = np.array([0.1, 0.0, 10.0])
    R, _ = g.look_at(C, np.zeros(3))
    assert _is_rotation(R)
    Rs, _ = _spec_pose(C, np.zeros(3), 0.0)
    assert np.abs(R - Rs).max() < TOL["pose_exact"]
    assert R[0] @ [1.0, 0, 0] == pytest.approx(0.0, abs=1e-15)  # x = e1 x z is orthogonal to e1


def test_look_at_roll_rotates_about_optical_axis():
    C = np.array([3.0, -4.0, 8.0])
    R0, t0 = g.look_at(C, np.zeros(3))
    R1, t1 = g.look_at(C, np.zeros(3), roll=0.4)
    assert np.abs(t1 - t0).max() < 1e-14  # the same centre: t = -R C, |R C| unchanged by roll about z
    assert np.abs(R1.T @ t1 - R0.T @ t0).max() < 1e-14
    assert R1[2] == pytest.approx(R0[2], abs=1e-15)  # same optical axis
    assert g.angle_between_rotations(R0, R1) == pytest.approx(0.4, abs=TOL["angle"])
