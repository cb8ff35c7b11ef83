"""Render a view of a :class:`~.scene.DeskScene` by inverse warping with texture sampling.

For every output pixel, ``ss x ss`` sub-samples at ``u = i + (k + 0.5)/ss - 0.5`` (pixel centres
at integers, so the sub-samples tile the pixel's square ``[i - 0.5, i + 0.5]``) are undistorted
(OpenCV's Brown-Conrady model inverted by Newton's method on a coarse grid, then tensor-product
cubic interpolation, stored as float32: round trip < 1e-4 px), turned into rays, intersected
with the target plane ``Z = 0`` (``x_cam = R X + t``) and looked up bilinearly in the sheet's
and the desk's reflectance textures with ``cv2.remap`` (INTER_LINEAR, OpenCV's 1/32-texel
weight grid). The supersampled radiance is convolved with the PSF, box-averaged to pixels
(pixel area integration), multiplied by the lamp's shading, vignetting and light gradient, and
exposed.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
import scipy.sparse as sp

from ...models.camera import CameraModel, distort_normalised
from .optics import PSF, apply_psf
from .printing import TextureGrid
from .scene import DeskScene
from .sensor import SensorSettings, expose, illumination_falloff

COARSE_STEP_PX = 8.0


def _newton_undistort(xy_d: np.ndarray, dist: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Normalised distorted (..., 2) to undistorted (..., 2) by Newton's method (float64)."""
    k1, k2, p1, p2, k3 = dist
    xd, yd = xy_d[..., 0], xy_d[..., 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
        fx = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - xd
        fy = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y - yd
        a = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        b = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        d = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        det = a * d - b * b
        dx, dy = (d * fx - b * fy) / det, (a * fy - b * fx) / det
        x, y = x - dx, y - dy
        if np.max(np.abs(dx) + np.abs(dy)) < 1e-15:
            break
    return np.stack([x, y], axis=-1)


def _cubic_matrix(fine: np.ndarray, coarse0: float, step: float, n_coarse: int) -> sp.csr_matrix:
    """Sparse (len(fine), n_coarse) matrix of 4-point Lagrange cubic interpolation weights from
    nodes ``coarse0 + j step`` to the positions ``fine``."""
    s = (fine - coarse0) / step
    j = np.clip(np.floor(s).astype(int), 1, n_coarse - 3)
    f = s - j
    w = np.stack([-f * (f - 1) * (f - 2) / 6, (f + 1) * (f - 1) * (f - 2) / 2,
                  -(f + 1) * f * (f - 2) / 2, (f + 1) * f * (f - 1) / 6], axis=1)
    cols = j[:, None] + np.arange(-1, 3)[None, :]
    rows = np.repeat(np.arange(len(fine)), 4)
    return sp.csr_matrix((w.ravel(), (rows, cols.ravel())), shape=(len(fine), n_coarse))


def subsample_positions(size: tuple[int, int], ss: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-sample pixel coordinates along x (w*ss,) and y (h*ss,)."""
    w, h = size
    o = (np.arange(ss) + 0.5) / ss - 0.5
    return (np.arange(w)[:, None] + o).ravel(), (np.arange(h)[:, None] + o).ravel()


@lru_cache(maxsize=4)
def _ray_grid_cached(key: tuple) -> np.ndarray:
    K = np.array(key[0]).reshape(3, 3)
    dist, size, ss = np.array(key[1]), key[2], key[3]
    cam = CameraModel(K, dist, size)
    us, vs = subsample_positions(size, ss)
    if not np.any(dist):
        out = cam.pixels_to_normalised(np.stack(np.meshgrid(us, vs), axis=-1)).astype(np.float32)
    else:
        st = COARSE_STEP_PX
        cu = np.arange(-0.5 - 2 * st, size[0] + 2 * st, st)
        cv = np.arange(-0.5 - 2 * st, size[1] + 2 * st, st)
        und = _newton_undistort(cam.pixels_to_normalised(np.stack(np.meshgrid(cu, cv), axis=-1)), cam.dist)
        Ax = _cubic_matrix(us, cu[0], st, len(cu))
        Ay = _cubic_matrix(vs, cv[0], st, len(cv))
        out = np.empty((len(vs), len(us), 2), np.float32)
        for c in range(2):
            out[..., c] = Ay @ (Ax @ und[..., c].T).T
    out.setflags(write=False)
    return out


def ray_grid(camera: CameraModel, ss: int) -> np.ndarray:
    """Undistorted normalised coordinates ``(x, y)`` of the rays through every sub-sample,
    float32 (h*ss, w*ss, 2), read-only (cached per camera and ``ss``)."""
    key = (tuple(camera.K.ravel().tolist()), tuple(camera.dist.tolist()), camera.image_size, int(ss))
    return _ray_grid_cached(key)


def roundtrip_error_px(camera: CameraModel, ss: int, n: int = 20000, seed: int = 0) -> float:
    """Largest distance (px) between sub-sample positions and the re-distortion of their rays
    (checks :func:`ray_grid` on ``n`` random sub-samples)."""
    xy = ray_grid(camera, ss)
    us, vs = subsample_positions(camera.image_size, ss)
    rng = np.random.default_rng(seed)
    r, c = rng.integers(0, len(vs), n), rng.integers(0, len(us), n)
    uv = camera.normalised_to_pixels(distort_normalised(xy[r, c].astype(np.float64), camera.dist))
    return float(np.max(np.hypot(uv[:, 0] - us[c], uv[:, 1] - vs[r])))


def _texel_affine(grid: TextureGrid) -> np.ndarray:
    """(3, 3) map from plane points (X, Y, 1) mm to texel coordinates (col, row, 1)."""
    s = grid.texel_mm
    return np.array([[1 / s, 0, -grid.x0 / s - 0.5], [0, -1 / s, grid.y1 / s - 0.5], [0, 0, 1]])


def plane_maps(
    camera: CameraModel, R: np.ndarray, t: np.ndarray, ss: int, affine: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Where the sub-sample rays hit the target plane: ``affine @ (X, Y, 1)`` (plane mm when
    ``affine`` is None), float32 (h*ss, w*ss, 2), and the mask of rays that hit the plane in
    front of the camera (None when all do)."""
    xy = ray_grid(camera, ss)
    Hinv = np.linalg.inv(np.c_[R[:, 0], R[:, 1], t])  # (X, Y, 1) = depth * Hinv @ (x, y, 1)
    M = Hinv if affine is None else affine @ Hinv
    out = cv2.perspectiveTransform(xy, M)
    h = Hinv[2]
    border = np.concatenate([xy[0], xy[-1], xy[:, 0], xy[:, -1]])
    # w = 1 / depth is linear in (x, y): its minimum over the ray grid is on the grid's border
    if np.min(border @ h[:2] + h[2]) > 1e-12:
        return out, None
    return out, (xy[..., 0] * h[0] + xy[..., 1] * h[1] + h[2]) > 1e-12


def _box_mean(img: np.ndarray, ss: int) -> np.ndarray:
    if ss == 1:
        return img
    h, w = img.shape[0] // ss, img.shape[1] // ss
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


def render_reflectance(
    scene: DeskScene, camera: CameraModel, R: np.ndarray, t: np.ndarray, ss: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Supersampled scene radiance under uniform light ((h*ss, w*ss) float32) and the plane
    points (mm, (h, w, 2) float32) seen at each pixel (the mean over its sub-samples; NaN where
    most sub-samples miss the plane).

    A sub-sample sees the sheet when all four texels of its bilinear look-up lie on the sheet
    (the sheet's border is thus placed to within one texel, then anti-aliased by the
    supersampling), the desk otherwise."""
    R, t = np.asarray(R, float), np.asarray(t, float)
    sheet = scene.sheet
    A = _texel_affine(sheet.grid)
    smap, front = plane_maps(camera, R, t, ss, A)
    D = _texel_affine(scene.desk_grid) @ np.linalg.inv(A)
    dmap = cv2.transform(smap, D[:2])
    img = cv2.remap(scene.desk, dmap, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=scene.wall)
    rows, cols = sheet.grid.shape
    coarse = smap[ss // 2 :: ss, ss // 2 :: ss]
    cu, cv = coarse[..., 0], coarse[..., 1]
    on = (cu > -2) & (cu < cols + 1) & (cv > -2) & (cv < rows + 1)
    if front is not None:
        on &= front[ss // 2 :: ss, ss // 2 :: ss]
    if np.any(on):
        r = np.flatnonzero(on.any(axis=1))
        c = np.flatnonzero(on.any(axis=0))
        win = (slice(max(r[0] - 2, 0) * ss, (r[-1] + 3) * ss), slice(max(c[0] - 2, 0) * ss, (c[-1] + 3) * ss))
        sheet_img = cv2.remap(sheet.reflectance, smap[win], None, cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        np.copyto(img[win], sheet_img, where=~np.isnan(sheet_img))
    if front is not None:
        img[~front] = scene.wall
    plane = cv2.transform(_box_mean(smap, ss), np.linalg.inv(A)[:2])
    if front is not None:  # pixels that mostly see no plane: no plane point
        plane[_box_mean(front.astype(np.float32), ss) < 0.5] = np.nan
    return img, plane


def render_image(
    scene: DeskScene,
    camera: CameraModel,
    R: np.ndarray,
    t: np.ndarray,
    psf: PSF,
    sensor: SensorSettings,
    rng: np.random.Generator,
    ss: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """The output image and its relative irradiance before exposure ((h, w) float32)."""
    img, plane = render_reflectance(scene, camera, R, t, ss)
    img = apply_psf(img, psf, 1.0 / ss)
    rad = _box_mean(img, ss)
    if scene.shading > 0:
        light = scene.illumination(plane[..., 0], plane[..., 1])
        rad *= np.where(np.isfinite(light), light, 1.0)
    falloff = illumination_falloff(sensor, camera.image_size, camera.K)
    if falloff is not None:
        rad *= falloff
    return expose(rad, sensor, rng), rad
