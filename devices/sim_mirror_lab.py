"""The annular-mirror scene of the simulated lab: the sim camera watches an emissive display (the
sim projector's output) through a planar annular mirror lying on a board with printed lines.

Frames and units (those of :mod:`labtool.sim.mirror_rig`): the world frame is the camera frame
(x right, y down, z forward, mm). The display pose is ``X_cam = R X_display + T``, the display
frame with its origin at the top-left pixel, x along the columns, y along the rows, pixel
``(m, n)`` at ``(m p, n p, 0)``. The mirror plane is ``n . X = d`` with ``n`` pointing away from
the camera and ``d = n . C`` (C the rim centre); the board lies ``board offset`` mm behind it and
its lines are given in the in-plane basis ``e1 = normalize(n x (1, 0, 0))``, ``e2 = n x e1``.

How a frame is made (exact for an emissive display seen through a planar mirror): the radiance a
camera sub-sample ray brings back is the radiance of the scene with the display black, plus
``gain * (emission(value) - emission(0))`` where the ray ends on a display pixel after its mirror
bounce (``gain`` the mirror's reflectivity; nothing else in the scene depends on the display).
So, once per lab (lazily, at the first frame, or by :meth:`MirrorLab.prepare`):

1. the scene with the display black is ray cast with the lab's adaptive supersampling
   (:func:`labtool.sim.render_radiance`: board, printed lines, rims, the hole, the room), then
   blurred and integrated to pixels: the static background (radiance, unit exposure);
2. :func:`labtool.sim.mirror_scene.display_pixel_map` is ray cast for ``ss x ss`` jittered
   sub-samples (seed ``map_seed``) of every pixel that can see the display: which display pixel
   each sub-sample sees, and with which gain.

Each frame then scatters the shown image through that map into a supersampled radiance image of
the region around the mirror, gives it the same optical blur and pixel integration, adds it to the
background, scales by the exposure and adds the sensor noise of the frame's generator (the sim
camera seeds it per frame), then quantises: the pipeline of
:func:`labtool.sim.mirror_scene.synthesize_mirror_frames`, one frame at a time.

Ground truth: ``frame.truth`` (the sim camera's ``metadata["truth"]``) is a :class:`MirrorFrameTruth`,
a :class:`labtool.sim.FrameTruth` whose :meth:`MirrorFrameTruth.to_dict` gives plain lists and
floats for JSON: ``R``, ``T`` (display pose), ``rvec``, ``mirror_normal`` (n), ``mirror_distance_mm``
(d), ``mirror_centre``, ``pose_angle_deg``, ``radii_mm``, ``display_size``, ``pitch_mm``, ``K``,
``dist``, ``camera`` and the render settings.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from labtool.models.camera import CameraModel
from labtool.sim import Frame, RenderSettings, Scene, render_radiance
from labtool.sim.display import Display
from labtool.sim.mirror import LineBoard
from labtool.sim.mirror_rig import MirrorRig, bisector_normal, line_points, rim_points
from labtool.sim.mirror_scene import (
    _blur_integrate,
    _display_region,
    _jittered_offsets,
    _quantise,
    build_mirror_scene,
    display_pixel_map,
)
from labtool.sim.render import FrameTruth

from .sim_lab import LabBase, LabState, scaled_camera


@dataclass(frozen=True)
class DisplaySetup:
    """The emissive display the sim projector drives.

    resolution: ``(W, H)`` pixels (the sim projector's resolution); pitch_mm: pixel pitch.
    R, T: pose, ``X_cam = R X_display + T`` (mm).
    luminance: radiance of a white pixel (1.0 = white paper under the room light);
    black_level: emission of a black pixel as a fraction of white; bezel_mm: dark frame width.
    """

    resolution: tuple[int, int]
    pitch_mm: float
    R: np.ndarray
    T: np.ndarray
    luminance: float = 1.0
    black_level: float = 0.0
    bezel_mm: float = 8.0

    @classmethod
    def facing(
        cls,
        resolution: tuple[int, int],
        pitch_mm: float,
        centre_mm,
        aim_mm,
        roll_deg: float = 0.0,
        **kwargs,
    ) -> DisplaySetup:
        """A display whose active area is centred at ``centre_mm`` (camera frame), facing
        ``aim_mm`` (its normal through that point), rows along the camera's x axis projected into
        the screen plane, then rolled by ``roll_deg`` about its normal (right-handed about the
        display's z, which points into the screen)."""
        C, A = np.asarray(centre_mm, float), np.asarray(aim_mm, float)
        z = (C - A) / np.linalg.norm(C - A)  # into the screen, away from its viewer
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-9:
            raise ValueError("the display cannot face along the camera's x axis")
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        x, y = c * x + s * y, -s * x + c * y
        R = np.column_stack([x, y, z])
        W, H = resolution
        T = C - R @ np.array([(W - 1) * pitch_mm / 2, (H - 1) * pitch_mm / 2, 0.0])
        return cls((int(W), int(H)), float(pitch_mm), R, T, **kwargs)

    @property
    def centre_mm(self) -> np.ndarray:
        """Camera-frame centre (3,) of the active area (mm)."""
        W, H = self.resolution
        return self.R @ np.array([(W - 1) * self.pitch_mm / 2, (H - 1) * self.pitch_mm / 2, 0.0]) + self.T


@dataclass(frozen=True)
class MirrorSetup:
    """The annular mirror: rim centre ``centre_mm`` (camera frame), unit ``normal`` (away from
    the camera), ``outer_radius_mm`` / ``inner_radius_mm`` and ``reflectivity``."""

    centre_mm: np.ndarray
    normal: np.ndarray
    outer_radius_mm: float = 47.498
    inner_radius_mm: float = 12.5
    reflectivity: float = 0.9

    def __post_init__(self) -> None:
        C = np.asarray(self.centre_mm, float)
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        if n @ C < 0:  # either sign may be given: orient away from the camera
            n = -n
        object.__setattr__(self, "centre_mm", C)
        object.__setattr__(self, "normal", n)
        if not 0 <= self.inner_radius_mm < self.outer_radius_mm:
            raise ValueError(
                "mirror radii must satisfy 0 <= inner < outer, got "
                f"{self.inner_radius_mm:g}, {self.outer_radius_mm:g} mm"
            )

    @classmethod
    def aimed(cls, centre_mm, display_centre_mm, **kwargs) -> MirrorSetup:
        """A mirror at ``centre_mm`` whose normal reflects the camera ray to its centre onto
        ``display_centre_mm``."""
        C = np.asarray(centre_mm, float)
        return cls(C, bisector_normal(C, display_centre_mm), **kwargs)

    @classmethod
    def at_pose_angle(
        cls, pose_angle_deg: float, path_mm, display_centre_mm, *, tolerance_deg: float = 1e-6, **kwargs
    ) -> MirrorSetup:
        """The :meth:`aimed` mirror whose centre lies on the segment ``path_mm = (start, end)``
        (camera frame, mm) where its pose angle (``arccos |n_z|``, degrees) is ``pose_angle_deg``,
        found by bisection (the angle must grow from start to end). ValueError if the path does not
        reach that angle."""
        a, b = (np.asarray(p, float) for p in path_mm)

        def angle(t: float) -> float:
            n = bisector_normal(a + t * (b - a), display_centre_mm)
            return float(np.degrees(np.arccos(min(abs(n[2]), 1.0))))

        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if angle(mid) < pose_angle_deg:
                lo = mid
            else:
                hi = mid
        t = 0.5 * (lo + hi)
        if abs(angle(t) - pose_angle_deg) > tolerance_deg:
            raise ValueError(
                f"the mirror path reaches pose angles {angle(0.0):.1f} to {angle(1.0):.1f} deg, "
                f"not {pose_angle_deg:g} deg"
            )
        return cls.aimed(a + t * (b - a), display_centre_mm, **kwargs)

    @property
    def pose_angle_deg(self) -> float:
        """Angle between the mirror normal and the optical axis (degrees)."""
        return float(np.degrees(np.arccos(min(abs(self.normal[2]), 1.0))))


@dataclass(frozen=True)
class BoardSetup:
    """The board under the mirror: ``segments`` (K, 2, 2) printed line end points in the in-plane
    basis ``(e1, e2)`` (mm), ``offset_mm`` behind the mirror surface, ``size_mm`` (w, h) centred on
    the mirror, lines ``line_width_mm`` wide; ``paper`` and ``ink`` reflectances."""

    segments: np.ndarray
    offset_mm: float = 3.0
    size_mm: tuple[float, float] = (600.0, 600.0)
    line_width_mm: float = 2.0
    paper: float = 0.8
    ink: float = 0.06


@dataclass
class MirrorFrameTruth(FrameTruth):
    """The ground truth of a frame of the mirror scene: a :class:`FrameTruth` (camera; poses
    ``"display"`` = ``(R, T)``, ``"mirror"`` and ``"board"`` in their object frames; exact image
    features ``"mirror/outer_rim"``, ``"mirror/inner_rim"``, ``"board/line_<k>"``) with the whole
    setup as ``rig``."""

    rig: MirrorRig | None = None

    @property
    def mirror_normal(self) -> np.ndarray:
        """Mirror plane normal ``n`` (3,), away from the camera."""
        return self.rig.n

    @property
    def mirror_distance_mm(self) -> float:
        """Mirror plane offset ``d = n . C`` (mm)."""
        return self.rig.d

    def to_dict(self) -> dict:
        """JSON-ready ground truth (plain lists and floats; mm, degrees in ``*_deg`` keys):
        :meth:`MirrorRig.to_dict` (``R``, ``T``, ``rvec``, ``mirror_normal``, ``mirror_distance_mm``,
        ``mirror_centre``, ``pose_angle_deg``, ``radii_mm``, ...) plus ``K``, ``dist``, ``kind``
        and ``render`` (the settings the frame was rendered with)."""
        out = {"kind": "annular-mirror", **self.rig.to_dict()}
        out["K"] = self.camera.K.tolist()
        out["dist"] = self.camera.dist.tolist()
        if self.settings is not None:
            s = self.settings
            out["render"] = {
                "supersample": s.supersample,
                "blur_px": float(s.blur_px),
                "noise_grey": float(s.noise_grey),
                "exposure": float(s.exposure),
            }
        return out


@dataclass
class _Prepared:
    """What a lab computes once: the scene, the static background and the display map."""

    scene: Scene
    display: Display
    base: np.ndarray  # (h, w) float64: blurred, pixel-integrated radiance with the display black
    box: tuple[int, int, int, int] | None  # (r0, r1, c0, c1) region the display contributes to
    flat: np.ndarray  # (K,) index of each display-seeing sub-sample in the supersampled box
    index: np.ndarray  # (K,) row-major display pixel index n W + m
    gain: np.ndarray  # (K,) float32 reflectivity product along the path
    truth: MirrorFrameTruth = field(repr=False)


class MirrorLab(LabBase):
    """The annular-mirror scene (see the module doc), shared by the sim camera and projector.

    Parameters
    ----------
    camera: the simulated camera's exact model (at the origin of the camera = world frame).
    display: the display (it is :attr:`projector`: the sim projector shows images on it).
    mirror: the annular mirror; board: the board with the printed lines.
    settings: render settings at the reference exposure (supersampling, blur, noise).
    ambient: room illumination of the board (1.0 = paper at its reflectance).
    background: radiance of rays that hit nothing (a dim lab).
    map_seed: seed of the sub-sample jitter of the display map (fixed per lab).
    roles, axes: a rig, if the profile has one; it moves nothing in this scene.
    """

    def __init__(
        self,
        camera: CameraModel,
        display: DisplaySetup,
        mirror: MirrorSetup,
        board: BoardSetup,
        *,
        settings: RenderSettings | None = None,
        ambient: float = 1.0,
        background: float = 0.08,
        map_seed: int = 0,
        roles: Mapping[str, str] | None = None,
        axes: Mapping[str, float] | None = None,
    ) -> None:
        super().__init__(camera, roles=roles or {}, axes=axes, projector=display)
        self.display = display
        self.mirror = mirror
        self.board = board
        self.settings = settings or RenderSettings()
        self.ambient = ambient
        self.background = background
        self.map_seed = map_seed
        self.rig = MirrorRig(
            camera,
            display.R,
            display.T,
            display.resolution,
            display.pitch_mm,
            mirror.normal,
            mirror.centre_mm,
            (mirror.outer_radius_mm, mirror.inner_radius_mm),
            np.asarray(board.segments, float),
            board.offset_mm,
        )
        self._prepare_lock = threading.Lock()
        self._prepared: _Prepared | None = None

    # -- scene ------------------------------------------------------------------------------
    def build_scene(self) -> Scene:
        """The ray-castable scene (camera frame): ``"mirror"``, ``"board"`` and ``"display"`` (black)."""
        b, d = self.board, self.display
        scene = build_mirror_scene(
            self.rig,
            board_size_mm=b.size_mm,
            reflectivity=self.mirror.reflectivity,
            background=self.background,
        )
        scene.ambient = self.ambient
        board: LineBoard = scene.find("board")
        board.line_width_mm, board.paper, board.ink = b.line_width_mm, b.paper, b.ink
        disp: Display = scene.find("display")
        disp.luminance, disp.black_level, disp.bezel_mm = d.luminance, d.black_level, d.bezel_mm
        disp.show(np.zeros(disp.shape, np.float32))
        return scene

    def prepare(self) -> None:
        """Compute the static background and the display map now (else at the first frame).
        Thread-safe; a few seconds for a 1280x960 camera at 4x4 supersampling."""
        self._get_prepared()

    def _get_prepared(self) -> _Prepared:
        with self._prepare_lock:
            if self._prepared is None:
                self._prepared = self._compute()
            return self._prepared

    def _compute(self) -> _Prepared:
        scene = self.build_scene()
        disp: Display = scene.find("display")
        cam, st = self.camera, self.settings
        ss = st.supersample
        base = _blur_integrate(render_radiance(scene, cam, np.eye(3), np.zeros(3), ss), ss, st.blur_px)
        box, flat, index, gain = self._display_map(scene, ss)
        rig = self.rig
        features = {"mirror/outer_rim": rim_points(rig, 0), "mirror/inner_rim": rim_points(rig, 1)}
        features |= {f"board/line_{k}": p for k, p in enumerate(line_points(rig))}
        R_plane = rig.R_world_plane
        poses = {
            "display": (rig.R_display.copy(), rig.T_display.copy()),
            "mirror": (R_plane, rig.C.copy()),
            "board": (R_plane, rig.C + rig.board_offset_mm * rig.n),
        }
        for a in [*features.values(), *(x for pose in poses.values() for x in pose)]:
            a.setflags(write=False)  # shared by every frame's truth
        truth = MirrorFrameTruth(cam, np.eye(3), np.zeros(3), poses, features, st, rig)
        return _Prepared(scene, disp, base, box, flat, index, gain, truth)

    def _display_map(
        self, scene: Scene, ss: int
    ) -> tuple[tuple[int, int, int, int] | None, np.ndarray, np.ndarray, np.ndarray]:
        """The sub-samples that see the display: ``(box, flat, index, gain)`` (see :class:`_Prepared`).

        Candidate pixels: centre rays over the image box of the rims and the display that end on
        the display, grown by two pixels (partly covered neighbours); the box is their bounding box
        grown by the blur's reach. Each candidate pixel gets ``ss x ss`` stratified jittered
        sub-samples, ray cast in float64.
        """
        cam, blur = self.camera, self.settings.blur_px
        w, h = cam.image_size
        empty = np.zeros(0, np.int64)
        region = _display_region(scene, cam)
        if region is None:
            return None, empty, empty, np.zeros(0, np.float32)
        br0, br1, bc0, bc1 = region
        uu, vv = np.meshgrid(np.arange(bc0, bc1, dtype=float), np.arange(br0, br1, dtype=float))
        idx_c, _ = display_pixel_map(scene, cam, np.c_[uu.ravel(), vv.ravel()])
        seen = np.zeros((h, w), bool)
        seen[br0:br1, bc0:bc1] = (idx_c >= 0).reshape(br1 - br0, bc1 - bc0)
        if not seen.any():
            return None, empty, empty, np.zeros(0, np.float32)
        pad = int(np.ceil(4 * blur)) + 2
        rows, cols = np.nonzero(seen)
        r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)
        c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)
        near = seen.copy()
        for _ in range(2):
            near[1:] |= near[:-1].copy()
            near[:-1] |= near[1:].copy()
            near[:, 1:] |= near[:, :-1].copy()
            near[:, :-1] |= near[:, 1:].copy()
        pr, pc = np.nonzero(near)
        offs = _jittered_offsets(ss, len(pr), np.random.default_rng(self.map_seed))
        sub = (np.c_[pc, pr][:, None, :].astype(float) + offs).reshape(-1, 2)
        index, gain = display_pixel_map(scene, cam, sub)
        hit = np.flatnonzero(index >= 0)
        pix, s_ = np.divmod(hit, ss * ss)
        sr, sc = np.divmod(s_, ss)
        flat = ((pr[pix] - r0) * ss + sr) * ((c1 - c0) * ss) + (pc[pix] - c0) * ss + sc
        return (r0, r1, c0, c1), flat, index[hit], gain[hit].astype(np.float32)

    # -- frames -----------------------------------------------------------------------------
    def render(
        self, state: LabState, *, exposure_scale: float = 1.0, rng: np.random.Generator | None = None
    ) -> Frame:
        """The frame the camera captures while the display shows ``state.projector_image``
        (black if nothing was shown), at ``exposure_scale`` times the reference exposure, noise
        from ``rng``; ``frame.truth`` is a :class:`MirrorFrameTruth`."""
        p = self._get_prepared()
        rng = rng if rng is not None else np.random.default_rng(0)
        st = replace(self.settings, exposure=self.settings.exposure * exposure_scale)
        ss = st.supersample
        grey = p.base * st.exposure
        img = state.projector_image
        if img is not None and p.box is not None:
            val = (img.mean(axis=2) if img.ndim == 3 else img).reshape(-1)[p.index]
            if np.any(val):
                r0, r1, c0, c1 = p.box
                delta = np.zeros((r1 - r0) * ss * (c1 - c0) * ss, np.float32)
                delta[p.flat] = p.gain * (p.display.emission(val) - p.display.emission(0.0))
                hi = delta.reshape((r1 - r0) * ss, (c1 - c0) * ss)
                grey[r0:r1, c0:c1] += _blur_integrate(hi, ss, st.blur_px) * st.exposure
        truth = replace(p.truth, settings=st, poses=dict(p.truth.poses), features=dict(p.truth.features))
        return Frame(_quantise(grey, st, rng), truth)

    def scaled(self, factor: float) -> MirrorLab:
        """The same scene seen by a camera with ``factor`` times the resolution and the same field
        of view (its own state, starting from this lab's rig axes; its own cached map)."""
        return MirrorLab(
            scaled_camera(self.camera, factor),
            self.display,
            self.mirror,
            self.board,
            settings=self.settings,
            ambient=self.ambient,
            background=self.background,
            map_seed=self.map_seed,
            roles=self.roles,
            axes=self.snapshot().axes,
        )
