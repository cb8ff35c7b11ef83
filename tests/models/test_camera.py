"""labtool.models.camera: Brown-Conrady distortion, its inverse, projection vs OpenCV, serialisation."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from labtool import geometry as g
from labtool.errors import InputError, ShapeError
from labtool.models import CameraModel, distort_normalised, undistort_normalised

TOL = {
    "round_trip_norm": 1e-12,  # undistort(distort(x)) - x in normalised coordinates (spec for this module)
    "round_trip_px": 1e-10,  # the same through K, in pixels (f ~ 1100 px)
    "vs_cv2_px": 1e-9,  # project vs cv2.projectPoints
    "k_inverse_px": 1e-10,  # normalised_to_pixels(pixels_to_normalised(uv)) - uv
}

SIZE = (1280, 960)
K_SKEW = np.array([[1100.0, 0.8, 640.0], [0.0, 1050.0, 480.0], [0.0, 0.0, 1.0]])
K_NOSKEW = np.array([[1100.0, 0.0, 652.3], [0.0, 1050.0, 470.9], [0.0, 0.0, 1.0]])

DISTORTIONS = {
    "none": (0.0, 0.0, 0.0, 0.0, 0.0),
    "barrel_k1": (-0.1, 0.0, 0.0, 0.0, 0.0),
    "k1_k2": (-0.25, 0.08, 0.0, 0.0, 0.0),
    "pincushion_k3": (0.1, -0.02, 0.0, 0.0, 0.003),
    "k3": (-0.28, 0.12, 0.0, 0.0, -0.03),
    "tangential": (0.0, 0.0, 0.002, -0.0015, 0.0),
    "full": (-0.3, 0.1, 0.002, 0.001, -0.02),
}


def _image_grid(nx=41, ny=31) -> np.ndarray:
    """Pixel grid over the whole image, including the outer pixel edges."""
    u, v = np.meshgrid(np.linspace(-0.5, SIZE[0] - 0.5, nx), np.linspace(-0.5, SIZE[1] - 0.5, ny))
    return np.c_[u.ravel(), v.ravel()]


def _world_points(rng, n=60) -> np.ndarray:
    return np.c_[rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(3.0, 8.0, n)]


# -- shapes and errors -------------------------------------------------------------------------


def test_camera_model_shape_guard():
    with pytest.raises(ShapeError):
        CameraModel(np.eye(3, 4))
    with pytest.raises(InputError):
        CameraModel(K_SKEW, dist=np.zeros(6))


def test_camera_model_pads_distortion_and_types():
    cam = CameraModel(K_SKEW.tolist(), dist=[-0.1, 0.01], image_size=(640.0, 480.0))
    assert cam.K.dtype == float
    assert cam.dist.shape == (5,)
    assert np.array_equal(cam.dist, [-0.1, 0.01, 0, 0, 0])
    assert cam.image_size == (640, 480)
    assert all(isinstance(x, int) for x in cam.image_size)


def test_output_shapes():
    cam = CameraModel(K_SKEW, DISTORTIONS["full"], SIZE)
    rng = np.random.default_rng(0)
    X = _world_points(rng, 7)
    assert cam.project(X, np.eye(3), np.zeros(3)).shape == (7, 2)
    assert cam.project_camera_points(X.reshape(7, 1, 3)).shape == (7, 1, 2)  # batch dimensions kept
    uv = _image_grid(5, 4)
    assert cam.undistort_pixels(uv).shape == (20, 2)
    assert cam.rays(uv).shape == (20, 3)
    assert distort_normalised(np.zeros((2, 3, 2)), cam.dist).shape == (2, 3, 2)
    assert undistort_normalised(np.zeros((2, 3, 2)), cam.dist).shape == (2, 3, 2)


@pytest.mark.parametrize("func", [distort_normalised, undistort_normalised])
def test_distortion_shape_guards(func):
    with pytest.raises(ShapeError):
        func(np.full((4, 3), 0.1), np.array(DISTORTIONS["full"]))


# -- distortion round trips ----------------------------------------------------------------------


@pytest.mark.parametrize("name", list(DISTORTIONS))
def test_distort_undistort_round_trip_over_image(name):
    dist = np.array(DISTORTIONS[name])
    cam = CameraModel(K_SKEW, dist, SIZE)
    uv = _image_grid()
    xy = cam.pixels_to_normalised(uv)
    # ideal -> distorted -> ideal
    back = undistort_normalised(distort_normalised(xy, dist), dist)
    assert not np.isnan(back).any()
    assert np.abs(back - xy).max() < TOL["round_trip_norm"]
    # observed (distorted) -> ideal -> distorted
    ideal = undistort_normalised(xy, dist)
    assert not np.isnan(ideal).any()
    assert np.abs(distort_normalised(ideal, dist) - xy).max() < TOL["round_trip_norm"]
    # in pixels: undistort_pixels of a distorted projection is the pinhole projection
    pin = CameraModel(K_SKEW, np.zeros(5), SIZE)
    X = np.c_[ideal, np.ones(len(ideal))] * 4.0
    assert np.abs(cam.undistort_pixels(cam.project_camera_points(X)) - pin.project_camera_points(X)).max() \
        < TOL["round_trip_px"]
    assert np.abs(cam.project_camera_points(X) - uv).max() < TOL["round_trip_px"]


@pytest.mark.parametrize("name", list(DISTORTIONS))
def test_rays_reproject(name):
    cam = CameraModel(K_SKEW, DISTORTIONS[name], SIZE)
    uv = _image_grid(11, 9)
    r = cam.rays(uv)
    assert np.array_equal(r[:, 2], np.ones(len(r)))
    assert np.abs(cam.project_camera_points(r * 3.7) - uv).max() < TOL["round_trip_px"]


def test_undistort_without_distortion_is_identity_copy():
    xy = np.array([[0.1, -0.2], [0.3, 0.4]])
    out = undistort_normalised(xy, np.zeros(5))
    assert np.array_equal(out, xy)
    assert out is not xy


def test_undistort_outside_the_fold_is_nan():
    """k1 = -0.5: r (1 - 0.5 r^2) peaks at r_d = 0.544; a distorted radius of 0.7 has no preimage."""
    dist = np.array([-0.5, 0.0, 0.0, 0.0, 0.0])
    out = undistort_normalised(np.array([[0.1, 0.05], [0.7, 0.0]]), dist)
    assert np.isfinite(out[0]).all()
    assert np.abs(distort_normalised(out[:1], dist) - [0.1, 0.05]).max() < TOL["round_trip_norm"]
    assert np.isnan(out[1]).all()


def test_distortion_formula():
    """Conventions: x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2),
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y."""
    k1, k2, p1, p2, k3 = DISTORTIONS["full"]
    x, y = 0.31, -0.22
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    expected = [x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]
    assert distort_normalised(np.array([x, y]), DISTORTIONS["full"]) == pytest.approx(expected, abs=1e-16)


# -- projection ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(DISTORTIONS))
@pytest.mark.parametrize("seed", range(3))
def test_project_matches_cv2(name, seed):
    rng = np.random.default_rng(seed)
    dist = np.array(DISTORTIONS[name])
    cam = CameraModel(K_NOSKEW, dist, SIZE)
    X = _world_points(rng)
    rvec = rng.uniform(-0.4, 0.4, 3)
    t = rng.uniform(-0.5, 0.5, 3)
    ours = cam.project(X, g.R_from_rvec(rvec), t)
    theirs, _ = cv2.projectPoints(X, rvec, t, K_NOSKEW, dist)
    assert np.abs(ours - theirs.reshape(-1, 2)).max() < TOL["vs_cv2_px"]


def test_project_skew_term():
    """OpenCV ignores K[0, 1]; ours follows the conventions: u = fx x_d + s y_d + cx."""
    cam = CameraModel(K_SKEW, DISTORTIONS["full"], SIZE)
    X = np.array([[0.4, -0.3, 2.0]])
    xd = distort_normalised(X[:, :2] / X[:, 2:], cam.dist)[0]
    u = K_SKEW[0, 0] * xd[0] + K_SKEW[0, 1] * xd[1] + K_SKEW[0, 2]
    v = K_SKEW[1, 1] * xd[1] + K_SKEW[1, 2]
    assert cam.project(X, np.eye(3), np.zeros(3))[0] == pytest.approx([u, v], abs=TOL["vs_cv2_px"])


def test_pixels_normalised_inverse():
    cam = CameraModel(K_SKEW, np.zeros(5), SIZE)
    uv = _image_grid()
    assert np.abs(cam.normalised_to_pixels(cam.pixels_to_normalised(uv)) - uv).max() < TOL["k_inverse_px"]
    xy = cam.pixels_to_normalised(uv)
    m = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K_SKEW).T
    assert np.abs(xy - m[:, :2]).max() < 1e-15


def test_properties():
    cam = CameraModel(K_SKEW, np.zeros(5), SIZE)
    assert cam.fx == 1100.0
    assert cam.fy == 1050.0
    pp = cam.principal_point
    assert np.array_equal(pp, [640.0, 480.0])
    pp[0] = 0.0
    assert cam.K[0, 2] == 640.0  # a copy


# -- serialisation -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["none", "full"])
def test_to_dict_from_dict_round_trip(name):
    cam = CameraModel(K_SKEW, DISTORTIONS[name], (1920, 1080))
    d = json.loads(json.dumps(cam.to_dict()))  # through JSON, as written to disk
    assert set(d) == {"image_size", "K", "dist"}
    back = CameraModel.from_dict(d)
    assert np.array_equal(back.K, cam.K)
    assert np.array_equal(back.dist, cam.dist)
    assert back.image_size == cam.image_size


@pytest.mark.parametrize("key", ["K", "image_size"])
def test_from_dict_missing_key(key):
    d = CameraModel(K_SKEW, DISTORTIONS["full"], SIZE).to_dict()
    del d[key]
    with pytest.raises(InputError, match=key):
        CameraModel.from_dict(d)


def test_from_dict_dist_optional_and_bad_K():
    d = CameraModel(K_SKEW, DISTORTIONS["full"], SIZE).to_dict()
    del d["dist"]
    assert np.array_equal(CameraModel.from_dict(d).dist, np.zeros(5))
    d["K"] = [[1, 0, 0], [0, 1, 0]]
    with pytest.raises(ShapeError):
        CameraModel.from_dict(d)
