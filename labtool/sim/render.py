"""Rendering camera frames of a :class:`Scene`: supersampling, optical blur, noise, ground truth.

Each pixel is sampled at the centres of its ``ss x ss`` cells (pixel centres at integer
coordinates), adaptively: one ray per pixel first, all cells where the pixel's neighbourhood shows
an edge. Printed patterns are integrated analytically over each cell (the ink's signed distance
field along the cell's footprint, see :func:`labtool.sim.scene.layout_coverage`), so their edges
are anti-aliased without the bias of point sampling on a lattice (up to 0.3 px at the vertices of
a 4x4 grid) and without the noise of jittered sampling.
The optical blur (Gaussian, ``blur_px`` standard deviation in output pixels) is applied to the
supersampled radiance, which is then box-averaged to pixels (the sensor integrates over its
area), scaled by ``exposure``, given Gaussian noise of ``noise_grey`` grey levels, and quantised.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..models.camera import CameraModel, distort_normalised
from .raycast import Tracer
from .scene import PrintedSheet, Scene

_CHUNK_RAYS = 1 << 20


@dataclass(frozen=True)
class RenderSettings:
    """How a frame is rendered.

    supersample: sub-samples per pixel side (4 -> 16 rays per pixel).
    blur_px: optical blur, Gaussian sigma in output pixels (0 = none).
    noise_grey: sensor noise, Gaussian sigma in grey levels of the output (0 = none).
    exposure: grey level of radiance 1.0.
    bit_depth: 8 or 16 (``uint8`` / ``uint16`` output; ``exposure`` is in 8-bit levels).
    """

    supersample: int = 4
    blur_px: float = 0.7
    noise_grey: float = 2.0
    exposure: float = 255.0
    bit_depth: int = 8


@dataclass
class FrameTruth:
    """Ground truth behind a rendered frame.

    camera: the exact camera model (K, dist, image size).
    R_cam_world, t_cam_world: the camera pose, ``x_cam = R X_world + t``.
    poses: for each object name, ``(R_cam_obj, t_cam_obj)`` with ``x_cam = R x_obj + t``.
    features: exact image positions (N, 2) px of named layout features, keyed
        ``"<object>/<feature>"`` (e.g. ``"target/vertices"``), computed by projecting the layout's
        feature points through the camera model (with distortion).
    """

    camera: CameraModel
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    features: dict[str, np.ndarray] = field(default_factory=dict)
    settings: RenderSettings | None = None


@dataclass
class Frame:
    """A rendered image (H, W) with its ground truth."""

    image: np.ndarray
    truth: FrameTruth


@lru_cache(maxsize=4)
def _distortion_offsets(K_bytes: bytes, dist_bytes: bytes, size: tuple[int, int]) -> np.ndarray:
    """Distorted minus undistorted normalised coordinates at every pixel centre (H, W, 2)."""
    cam = CameraModel(np.frombuffer(K_bytes).reshape(3, 3), np.frombuffer(dist_bytes), size)
    w, h = size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    xd = cam.pixels_to_normalised(np.stack([uu, vv], -1))
    xu = cam.rays(np.stack([uu, vv], -1))[..., :2]
    off = xd - xu
    off[~np.isfinite(off)] = 0.0
    return off


def camera_rays(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    """Camera-frame ray directions (N, 3) ``(x, y, 1)`` through pixel positions ``uv`` (N, 2);
    NaN where the distortion cannot be inverted.

    The undistortion is exact to ~1e-12: bilinear interpolation of the per-pixel-centre offsets
    (cached per camera), then one Newton step, which converges quadratically from there.
    """
    w, h = camera.image_size
    xd = camera.pixels_to_normalised(uv)
    if np.any(camera.dist):
        off = _distortion_offsets(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)
        u, v = uv[:, 0], uv[:, 1]
        r0 = np.clip(np.floor(v).astype(int), 0, h - 2)
        c0 = np.clip(np.floor(u).astype(int), 0, w - 2)
        a = (v - r0)[:, None]
        b = (u - c0)[:, None]
        xy = xd - (
            (1 - a) * ((1 - b) * off[r0, c0] + b * off[r0, c0 + 1])
            + a * ((1 - b) * off[r0 + 1, c0] + b * off[r0 + 1, c0 + 1])
        )
        xy = _newton_step(xy, xd, camera.dist)
    else:
        xy = xd
    return np.c_[xy, np.ones(len(xy))]


def _newton_step(xy: np.ndarray, xd: np.ndarray, dist: np.ndarray) -> np.ndarray:
    k1, k2, p1, p2, k3 = dist
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    f = distort_normalised(xy, dist) - xd
    a = radial + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
    b = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
    d = radial + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
    det = a * d - b * b
    dx = (d * f[..., 0] - b * f[..., 1]) / det
    dy = (a * f[..., 1] - b * f[..., 0]) / det
    return np.stack([x - dx, y - dy], -1)


def _subsample_offsets(ss: int) -> np.ndarray:
    """Sub-sample positions (ss*ss, 2) relative to the pixel centre: the centres of the ss x ss
    cells, row-major (sample ``j * ss + i`` is cell column i, row j)."""
    o = (np.arange(ss) + 0.5) / ss - 0.5
    dv, du = np.meshgrid(o, o, indexing="ij")
    return np.c_[du.ravel(), dv.ravel()]


def _footprint(camera: CameraModel, R: np.ndarray, cell_px: float) -> np.ndarray:
    """World-frame change (2, 3) of a camera ray ``(x, y, 1)`` per ``cell_px`` pixels along u and v
    (pinhole part of the model; the lens's local scale change only widens or narrows the
    anti-aliasing ramp, symmetrically, so edge positions are unaffected)."""
    K = camera.K
    du = np.array([1.0 / K[0, 0], 0.0, 0.0])
    dv = np.array([-K[0, 1] / (K[0, 0] * K[1, 1]), 1.0 / K[1, 1], 0.0])
    return cell_px * np.vstack([du, dv]) @ R  # rows: R^T du, R^T dv


@lru_cache(maxsize=4)
def _centre_rays(K_bytes: bytes, dist_bytes: bytes, size: tuple[int, int]) -> np.ndarray:
    """Rays (H*W, 3) float32 through all pixel centres, row-major, cached per camera."""
    camera = CameraModel(np.frombuffer(K_bytes).reshape(3, 3), np.frombuffer(dist_bytes), size)
    uu, vv = np.meshgrid(np.arange(size[0], dtype=float), np.arange(size[1], dtype=float))
    return camera_rays(camera, np.c_[uu.ravel(), vv.ravel()]).astype(np.float32)


def _trace_pixels(
    tracer: Tracer,
    camera: CameraModel,
    R: np.ndarray,
    C: np.ndarray,
    uv: np.ndarray | None,
    ids: np.ndarray | None = None,
) -> np.ndarray:
    """Radiance (N,) along the camera rays through pixel positions ``uv`` (N, 2); ``uv=None``
    means all pixel centres (row-major), whose rays are cached."""
    rays = None
    if uv is None:
        rays = _centre_rays(camera.K.tobytes(), camera.dist.tobytes(), camera.image_size)
    n = len(rays) if uv is None else len(uv)
    out = np.zeros(n, np.float32)
    R32 = R.astype(np.float32)
    C32 = C.astype(np.float32)

    def chunk(i0: int) -> None:
        if rays is not None:
            d_cam = rays[i0 : i0 + _CHUNK_RAYS]
        else:
            d_cam = camera_rays(camera, uv[i0 : i0 + _CHUNK_RAYS]).astype(np.float32)
        bad = np.isnan(d_cam[:, 0])
        d = d_cam @ R32  # world directions R^T d, one per row
        d[bad] = R32[2]
        sub_ids = None if ids is None else np.empty(len(d), np.int16)
        rad = tracer.trace(C32, d, ids=sub_ids)
        rad[bad] = 0.0
        out[i0 : i0 + len(d)] = rad
        if ids is not None:
            sub_ids[bad] = -1
            ids[i0 : i0 + len(d)] = sub_ids

    # numpy releases the GIL in its kernels, so threads share the cores.
    starts = range(0, n, _CHUNK_RAYS)
    if len(starts) == 1:
        chunk(0)
    else:
        with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
            list(pool.map(chunk, starts))
    return out


def render_radiance(
    scene: Scene,
    camera: CameraModel,
    R_cam_world: np.ndarray,
    t_cam_world: np.ndarray,
    ss: int = 4,
    *,
    adaptive: bool = True,
    threshold: float = 0.01,
) -> np.ndarray:
    """Supersampled radiance image (H*ss, W*ss) float32 of ``scene`` seen by ``camera``.

    With ``adaptive`` (default) one ray is traced per pixel centre first; pixels whose 3x3
    neighbourhood shows another object or a radiance step above ``threshold`` are then traced
    at all ``ss x ss`` sub-samples, and the others are taken as uniform. Features narrower than
    about one pixel that fall between pixel centres can be missed; ``adaptive=False`` traces every
    sub-sample (about 10x slower). Rays are traced in float32 (hit points good to ~1e-4 px).
    """
    w, h = camera.image_size
    R = np.asarray(R_cam_world, float)
    C = -R.T @ np.asarray(t_cam_world, float)
    cells = Tracer(scene, footprint=_footprint(camera, R, 1.0 / ss))
    offs = _subsample_offsets(ss)
    if not adaptive:
        uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
        centres = np.c_[uu.ravel(), vv.ravel()]
        uv = (centres[:, None, :] + offs[None]).reshape(-1, 2)
        rad = _trace_pixels(cells, camera, R, C, uv).reshape(h, w, ss, ss)
        return rad.transpose(0, 2, 1, 3).reshape(h * ss, w * ss)
    ids = np.empty(w * h, np.int16)
    pixels = Tracer(scene, footprint=_footprint(camera, R, 1.0))
    rad_c = _trace_pixels(pixels, camera, R, C, None, ids).reshape(h, w)
    ids = ids.reshape(h, w)
    smooth_ids = [k for k, obj in enumerate(scene.objects) if not obj.antialias]
    fine = ~np.isin(ids, smooth_ids)  # steps inside backdrops are not supersampled
    mark = np.zeros((h, w), bool)
    # compare each pixel centre with its right, lower and two diagonal neighbours
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, h - dr), slice(max(0, -dc), w - max(0, dc)))
        b = (slice(dr, h), slice(max(0, dc), w - max(0, -dc)))
        step = (np.abs(rad_c[a] - rad_c[b]) > threshold) & fine[a] & fine[b]
        step |= ids[a] != ids[b]
        mark[a] |= step
        mark[b] |= step
    mark = _dilate(mark)
    hi = np.repeat(np.repeat(rad_c, ss, axis=0), ss, axis=1)
    rows, cols = np.nonzero(mark)
    if rows.size:
        uv = (np.c_[cols, rows][:, None, :].astype(float) + offs[None]).reshape(-1, 2)
        sub = _trace_pixels(cells, camera, R, C, uv).reshape(-1, ss, ss)
        hv = hi.reshape(h, ss, w, ss)
        hv[rows, :, cols, :] = sub
    return hi


def _dilate(mask: np.ndarray) -> np.ndarray:
    """3x3 binary dilation."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    m = out.copy()
    out[:, 1:] |= m[:, :-1]
    out[:, :-1] |= m[:, 1:]
    return out


def expose(
    radiance_hi: np.ndarray, ss: int, settings: RenderSettings, rng: np.random.Generator
) -> np.ndarray:
    """Blur, integrate over pixels, add noise and quantise a supersampled radiance image."""
    import cv2

    img = radiance_hi
    if settings.blur_px > 0:
        sigma = settings.blur_px * ss
        k = int(2 * np.ceil(4 * sigma) + 1)
        img = cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    h, w = img.shape[0] // ss, img.shape[1] // ss
    img = img.reshape(h, ss, w, ss).mean(axis=(1, 3), dtype=np.float64)
    grey = img * settings.exposure
    if settings.noise_grey > 0:
        grey = grey + rng.normal(0.0, settings.noise_grey, grey.shape)
    if settings.bit_depth == 16:
        return np.clip(np.rint(grey * 257.0), 0, 65535).astype(np.uint16)
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def render_exposures(
    scene: Scene,
    camera: CameraModel,
    R_cam_world: np.ndarray,
    t_cam_world: np.ndarray,
    settings: list[RenderSettings],
    rng: np.random.Generator,
) -> list[Frame]:
    """Render one pose once and expose it under several blur/noise ``settings`` (same
    ``supersample``); cheaper than :func:`render` per setting, and the frames share their truth."""
    ss = settings[0].supersample
    if any(st.supersample != ss for st in settings):
        raise ValueError("all settings must share one supersample factor")
    R = np.asarray(R_cam_world, float)
    t = np.asarray(t_cam_world, float)
    radiance = render_radiance(scene, camera, R, t, ss)
    truth = _truth(scene, camera, R, t, settings[0])
    return [Frame(expose(radiance, ss, st, rng), truth) for st in settings]


def _truth(
    scene: Scene, camera: CameraModel, R: np.ndarray, t: np.ndarray, settings: RenderSettings
) -> FrameTruth:
    truth = FrameTruth(camera=camera, R_cam_world=R, t_cam_world=t, settings=settings)
    for obj in scene.objects:
        R_co = R @ obj.R_world_obj
        t_co = R @ obj.t_world_obj + t
        truth.poses[obj.name] = (R_co, t_co)
        if isinstance(obj, PrintedSheet) and obj.layout is not None:
            for key, pts in obj.layout.features.items():
                P = np.c_[pts, np.zeros(len(pts))]
                truth.features[f"{obj.name}/{key}"] = camera.project(P, R_co, t_co)
    return truth


def render(
    scene: Scene,
    camera: CameraModel,
    R_cam_world: np.ndarray,
    t_cam_world: np.ndarray,
    settings: RenderSettings | None = None,
    rng: np.random.Generator | None = None,
) -> Frame:
    """Render one frame of ``scene`` with its ground truth.

    Parameters
    ----------
    scene: the objects and lights (mm, world frame).
    camera: intrinsics, distortion and image size of the simulated camera.
    R_cam_world, t_cam_world: camera pose, ``x_cam = R X_world + t`` (mm).
    settings: supersampling, blur, noise; default :class:`RenderSettings`.
    rng: noise generator; default ``np.random.default_rng(0)``.
    """
    settings = settings or RenderSettings()
    rng = rng if rng is not None else np.random.default_rng(0)
    R = np.asarray(R_cam_world, float)
    t = np.asarray(t_cam_world, float)
    radiance = render_radiance(scene, camera, R, t, settings.supersample)
    image = expose(radiance, settings.supersample, settings, rng)
    return Frame(image=image, truth=_truth(scene, camera, R, t, settings))
