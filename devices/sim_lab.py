"""The shared state of the simulated lab: what the sim camera sees, moved by the sim rig and lit by
the sim projector.

Frames (right-handed, mm): the world frame is the camera frame (x right, y down, z forward). The
rig's base frame ``rig`` has x right, y up and z towards the camera, its origin at the axes'
centre of rotation: ``X_cam = R_cam_rig @ X_rig + t_cam_rig``. The axes move a stage:
``X_rig = T + Ry(pan) @ Rx(tilt) @ Rz(roll) @ X_stage`` with ``T = (x, y, z)`` from linear axes,
so ``pan`` turns about the vertical, ``tilt`` about the horizontal axis. The printed target is
fixed to the stage: ``X_stage = R_stage_target @ x_target + t_stage_target``. Rig positions
arrive in axis units (degrees, mm) and are converted to radians here.

All state changes and :meth:`SimLab.snapshot` take one lock, so a frame is always rendered from
one consistent state: one rig pose and one projector image.

:class:`LabBase` holds that shared state (rig axes, projector image and counter) for every scene
the sim backends can look at: :class:`SimLab` (the printed target on the rig, lit by the
projector) and :class:`devices.sim_mirror_lab.MirrorLab` (an emissive display, driven by the sim
projector, seen through an annular mirror).
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from labtool.models.camera import CameraModel
from labtool.patterns.layout import Layout
from labtool.sim import Frame, RenderSettings, render, target_scene
from labtool.sim.scene import Projector as ProjectorLight

ROLES = ("pan", "tilt", "roll", "x", "y", "z")


def axis_rotation(axis: int, angle_rad: float) -> np.ndarray:
    """The right-handed rotation by ``angle_rad`` about coordinate axis 0 (x), 1 (y) or 2 (z)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic order: (y, z), (z, x), (x, y)
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def stage_pose(axes: Mapping[str, float], roles: Mapping[str, str]) -> tuple[np.ndarray, np.ndarray]:
    """``(R_rig_stage, t_rig_stage)`` for rig positions ``axes`` (axis letter -> deg or mm) whose
    roles are ``roles`` (axis letter -> one of :data:`ROLES`); missing axes count as 0."""
    by_role = {role: float(axes.get(name, 0.0)) for name, role in roles.items()}
    R = (
        axis_rotation(1, np.deg2rad(by_role.get("pan", 0.0)))
        @ axis_rotation(0, np.deg2rad(by_role.get("tilt", 0.0)))
        @ axis_rotation(2, np.deg2rad(by_role.get("roll", 0.0)))
    )
    t = np.array([by_role.get(k, 0.0) for k in ("x", "y", "z")])
    return R, t


@dataclass(frozen=True)
class ProjectorSetup:
    """The sim projector: ``(width, height)`` px, focal length ``f_px``, pose ``x_proj = R X + t``
    (world = camera frame), and the irradiance ``power`` of a white pixel."""

    resolution: tuple[int, int]
    f_px: float
    R_proj_world: np.ndarray
    t_proj_world: np.ndarray
    power: float = 0.5

    @classmethod
    def looking_at(
        cls, resolution: tuple[int, int], f_px: float, centre_mm, target_mm, power: float = 0.5
    ) -> ProjectorSetup:
        """A projector at ``centre_mm`` (camera frame) whose optical axis passes through ``target_mm``."""
        C, T = np.asarray(centre_mm, float), np.asarray(target_mm, float)
        z = (T - C) / np.linalg.norm(T - C)
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.vstack([x, np.cross(z, x), z])
        return cls(tuple(resolution), float(f_px), R, -R @ C, power)

    @property
    def K(self) -> np.ndarray:
        w, h = self.resolution
        return np.array([[self.f_px, 0, (w - 1) / 2], [0, self.f_px, (h - 1) / 2], [0, 0, 1]])


@dataclass(frozen=True)
class LabState:
    """One consistent state: rig ``axes`` (axis units), the projector image (float in [0, 1], or
    None when nothing was ever shown) and the projector's frame counter."""

    axes: dict[str, float]
    projector_image: np.ndarray | None
    projector_frame: int


def scaled_camera(camera: CameraModel, factor: float) -> CameraModel:
    """``camera`` with ``factor`` times the resolution and the same field of view (pixel centres at
    integers: ``c' = (c + 0.5) factor - 0.5``)."""
    K = camera.K.copy()
    K[:2] *= factor
    K[:2, 2] = (camera.K[:2, 2] + 0.5) * factor - 0.5
    w, h = camera.image_size
    return CameraModel(K, camera.dist, (round(w * factor), round(h * factor)))


class LabBase(ABC):
    """The state every simulated lab shares with the sim camera, projector and rig.

    Parameters
    ----------
    camera: the simulated camera's exact model (at the world origin, world = camera frame).
    roles: rig axis letter -> role (:data:`ROLES`); axes without a role are ignored by :meth:`set_axes`.
    axes: initial rig positions (axis units).
    projector: what the sim projector drives (anything with a ``resolution`` ``(width, height)``),
        or None when the lab has no projector.

    Subclasses implement :meth:`render` (a :class:`labtool.sim.Frame` of a :class:`LabState`) and
    :meth:`scaled`.
    """

    def __init__(
        self,
        camera: CameraModel,
        *,
        roles: Mapping[str, str],
        axes: Mapping[str, float] | None = None,
        projector=None,
    ) -> None:
        bad = {k: v for k, v in roles.items() if v not in ROLES}
        if bad:
            raise ValueError(f"unknown rig axis roles {bad}; use {ROLES}")
        self.camera = camera
        self.roles = dict(roles)
        self.projector = projector
        self._lock = threading.Lock()
        self._axes = {name: 0.0 for name in self.roles} | dict(axes or {})
        self._projector_image: np.ndarray | None = None
        self._projector_frame = 0

    # -- state ------------------------------------------------------------------------------
    def set_axes(self, positions: Mapping[str, float]) -> None:
        """Move the rig (axis units; axes without a role are ignored). Thread-safe."""
        with self._lock:
            self._axes.update({k: float(v) for k, v in positions.items() if k in self.roles})

    def show(self, image: np.ndarray, counter: int) -> None:
        """Put a projector image (uint8, the projector's resolution) up, with its frame counter."""
        img = np.asarray(image, np.float32) / 255.0
        img.setflags(write=False)
        with self._lock:
            self._projector_image = img
            self._projector_frame = counter

    def snapshot(self) -> LabState:
        """The current state, taken atomically."""
        with self._lock:
            return LabState(dict(self._axes), self._projector_image, self._projector_frame)

    @abstractmethod
    def render(
        self, state: LabState, *, exposure_scale: float = 1.0, rng: np.random.Generator | None = None
    ) -> Frame:
        """The frame the camera sees in ``state``: exposure ``exposure_scale`` times the reference,
        sensor noise drawn from ``rng``; ``frame.truth`` is the ground truth."""

    @abstractmethod
    def scaled(self, factor: float) -> LabBase:
        """A new lab (its own state, starting from this one's rig axes) seen by a camera with
        ``factor`` times the resolution and the same field of view: for fast tests."""


class SimLab(LabBase):
    """The simulated lab shared by the sim camera, projector and rig.

    Parameters
    ----------
    camera: the simulated camera's exact model.
    layout: the printed target.
    roles: rig axis letter -> role (:data:`ROLES`).
    R_cam_rig, t_cam_rig: the rig base in the camera frame (mm).
    R_stage_target, t_stage_target: the target on the rig's moving stage (mm).
    axes: initial rig positions (axis units).
    projector: the sim projector, or None.
    settings: render settings at the reference exposure.
    clutter_seed: a cluttered wall behind the target (None = uniform grey background).
    """

    def __init__(
        self,
        camera: CameraModel,
        layout: Layout,
        *,
        roles: Mapping[str, str],
        R_cam_rig: np.ndarray | None = None,
        t_cam_rig=(0.0, 0.0, 520.0),
        R_stage_target: np.ndarray | None = None,
        t_stage_target=(0.0, 0.0, 0.0),
        axes: Mapping[str, float] | None = None,
        projector: ProjectorSetup | None = None,
        settings: RenderSettings | None = None,
        clutter_seed: int | None = None,
        ambient: float = 1.0,
    ) -> None:
        super().__init__(camera, roles=roles, axes=axes, projector=projector)
        self.layout = layout
        self.R_cam_rig = np.diag([1.0, -1.0, -1.0]) if R_cam_rig is None else np.asarray(R_cam_rig, float)
        self.t_cam_rig = np.asarray(t_cam_rig, float)
        self.R_stage_target = np.eye(3) if R_stage_target is None else np.asarray(R_stage_target, float)
        self.t_stage_target = np.asarray(t_stage_target, float)
        self.settings = settings or RenderSettings()
        self.clutter_seed = clutter_seed
        self.ambient = ambient

    def mount_target(self, layout: Layout) -> None:
        """Fix another printed sheet to the rig's stage (what a recipe printed for this run)."""
        with self._lock:
            self.layout = layout

    # -- geometry and rendering -------------------------------------------------------------
    def target_pose(self, axes: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """``(R_cam_target, t_cam_target)``, ``x_cam = R @ x_target + t`` (mm), at rig ``axes``."""
        R_rs, t_rs = stage_pose(axes, self.roles)
        R_rt = R_rs @ self.R_stage_target
        t_rt = R_rs @ self.t_stage_target + t_rs
        return self.R_cam_rig @ R_rt, self.R_cam_rig @ t_rt + self.t_cam_rig

    def render(
        self, state: LabState, *, exposure_scale: float = 1.0, rng: np.random.Generator | None = None
    ) -> Frame:
        """Render ``state`` (see :func:`labtool.sim.render`); the frame's ``truth.poses["target"]``
        is the target pose in the camera frame."""
        R, t = self.target_pose(state.axes)
        scene = target_scene(self.layout, R, t, clutter_seed=self.clutter_seed)
        scene.ambient = self.ambient
        if state.projector_image is not None and self.projector is not None:
            p = self.projector
            scene.projectors.append(
                ProjectorLight(p.K, p.R_proj_world, p.t_proj_world, state.projector_image, p.power)
            )
        settings = replace(self.settings, exposure=self.settings.exposure * exposure_scale)
        return render(scene, self.camera, np.eye(3), np.zeros(3), settings, rng)

    def scaled(self, factor: float) -> SimLab:
        """A new lab (with its own state, starting from this one's) seen by a camera with ``factor``
        times the resolution and the same field of view: for fast tests."""
        return SimLab(
            scaled_camera(self.camera, factor),
            self.layout,
            roles=self.roles,
            R_cam_rig=self.R_cam_rig,
            t_cam_rig=self.t_cam_rig,
            R_stage_target=self.R_stage_target,
            t_stage_target=self.t_stage_target,
            axes=self.snapshot().axes,
            projector=self.projector,
            settings=self.settings,
            clutter_seed=self.clutter_seed,
            ambient=self.ambient,
        )
