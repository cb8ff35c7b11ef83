"""Random target poses and ready-made scenes for calibration views.

The world frame here is the camera frame (a stationary camera at the origin looking along +z);
the target (a printed sheet) is placed in front of it. ``tilt`` is the angle between the target
plane and the image plane (0 = fronto-parallel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..models.camera import CameraModel
from ..patterns.layout import Layout
from .scene import PlanarObject, PrintedSheet, Scene, TexturedWall, clutter_texture


@dataclass(frozen=True)
class ViewSampling:
    """How random calibration views are drawn.

    tilt_deg: range of target tilt against the image plane.
    image_radius_px: range of the projected size of the target (its circumradius), px.
    margin_px: every feature point stays this far inside the image.
    max_view_angle_deg: the line of sight makes at most this angle with the target normal.
    """

    tilt_deg: tuple[float, float] = (20.0, 60.0)
    image_radius_px: tuple[float, float] = (170.0, 300.0)
    margin_px: float = 30.0
    max_view_angle_deg: float = 72.0


def random_target_pose(
    rng: np.random.Generator,
    camera: CameraModel,
    feature_points_mm: np.ndarray,
    radius_mm: float,
    sampling: ViewSampling = ViewSampling(),
    max_tries: int = 2000,
) -> tuple[np.ndarray, np.ndarray]:
    """A random pose ``(R_cam_target, t_cam_target)`` keeping all features inside the image.

    Parameters
    ----------
    feature_points_mm: (N, 2) target-frame points that must project inside the image (with
        ``sampling.margin_px``), e.g. the dodecagon vertices.
    radius_mm: the target's size used to pick the distance for ``sampling.image_radius_px``.
    """
    w, h = camera.image_size
    f = 0.5 * (camera.fx + camera.fy)
    P = np.c_[feature_points_mm, np.zeros(len(feature_points_mm))]
    reach = sampling.margin_px + sampling.image_radius_px[0] * 0.6
    if 2 * reach >= min(w, h):
        raise InputError(
            f"a target of {sampling.image_radius_px[0]:g} px does not fit a {w}x{h} image",
            advice="lower ViewSampling.image_radius_px",
        )
    for _ in range(max_tries):
        tilt = np.deg2rad(rng.uniform(*sampling.tilt_deg))
        phi = rng.uniform(0, 2 * np.pi)
        roll = rng.uniform(0, 2 * np.pi)
        r_px = rng.uniform(*sampling.image_radius_px)
        r_px = min(r_px, (min(w, h) / 2 - sampling.margin_px) / 0.6 - 1)
        u = rng.uniform(sampling.margin_px + r_px * 0.6, w - sampling.margin_px - r_px * 0.6)
        v = rng.uniform(sampling.margin_px + r_px * 0.6, h - sampling.margin_px - r_px * 0.6)
        depth = f * radius_mm / r_px
        ray = camera.rays(np.array([[u, v]]))[0]
        t = ray / ray[2] * depth
        n = np.array([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
        a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(a, n)
        x /= np.linalg.norm(x)
        y = np.cross(n, x)
        c, s = np.cos(roll), np.sin(roll)
        x, y = c * x + s * y, -s * x + c * y
        R = np.column_stack([x, y, n])
        view = np.degrees(np.arccos(np.clip(-n @ t / np.linalg.norm(t), -1, 1)))
        if view > sampling.max_view_angle_deg:
            continue
        uv = camera.project(P, R, t)
        m = sampling.margin_px
        if (
            np.all(np.isfinite(uv))
            and uv[:, 0].min() > m
            and uv[:, 0].max() < w - 1 - m
            and uv[:, 1].min() > m
            and uv[:, 1].max() < h - 1 - m
        ):
            return R, t
    raise InputError(
        "could not place the target inside the image with the requested sampling",
        advice="lower image_radius_px or the tilt range",
    )


def target_scene(
    layout: Layout,
    R_cam_target: np.ndarray,
    t_cam_target: np.ndarray,
    *,
    clutter_seed: int | None = None,
    backdrop_mm: float = 900.0,
    extra: list[PlanarObject] | None = None,
) -> Scene:
    """A scene with the printed ``layout`` at the given pose in front of the camera at the origin.

    With ``clutter_seed`` a cluttered wall stands ``backdrop_mm`` behind the target's centre;
    without, the background is a uniform grey. ``extra`` objects (occluders, ...) are added.
    """
    objects: list[PlanarObject] = [PrintedSheet("target", R_cam_target, t_cam_target, layout=layout)]
    if clutter_seed is not None:
        z = float(t_cam_target[2]) + backdrop_mm
        tex = _cached_clutter(clutter_seed)
        objects.append(
            TexturedWall(
                "wall", np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, z]), texture=tex, extent_mm=2500.0
            )
        )
    objects.extend(extra or [])
    return Scene(objects=objects, background=0.35)


_CLUTTER: dict[int, np.ndarray] = {}


def _cached_clutter(seed: int) -> np.ndarray:
    if seed not in _CLUTTER:
        _CLUTTER[seed] = clutter_texture(np.random.default_rng(seed), size=2048, n_shapes=90).astype(
            np.float32
        )
    return _CLUTTER[seed]
