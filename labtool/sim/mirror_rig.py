"""Ground truth of display-mirror setups and their exact image features (no rendering).

The world frame is the camera frame (camera at the origin, x right, y down, z forward, mm).
The display pose is ``X_cam = R_display X_display + T_display`` with the display frame of
:mod:`labtool.sim.display`. The mirror plane is ``n . X = d``, ``n`` pointing away from the
camera, ``d = n . C``; the board with the printed lines lies ``board_offset_mm`` behind it.
In-plane coordinates use the basis of spec §9.1: ``e1 = normalize(n x (1, 0, 0))``,
``e2 = n x e1``; a point ``(a, b)`` is ``C + a e1 + b e2`` (plus ``board_offset_mm n`` on the board).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..geometry.rotations import R_from_rvec, rvec_from_R
from ..models.camera import CameraModel
from .mirror import cross_segments

PROTOCOL_K = np.array([[720.0, 0.0, 320.0], [0.0, 720.0, 240.0], [0.0, 0.0, 1.0]])
PROTOCOL_RVEC = np.array([1.1014, 1.3172, 1.2185])  # paper §5.1, as printed
PROTOCOL_T = np.array([100.0, 100.0, 100.0])
REFERENCE_CENTRES = np.array(
    [
        [-20.0, 10.0, 330.0],
        [30.0, -15.0, 300.0],
        [0.0, 40.0, 380.0],
        [-40.0, -30.0, 350.0],
        [10.0, 0.0, 260.0],
    ]
)


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The in-plane basis ``(e1, e2)`` of spec §9.1 for the unit normal ``n`` (3,)."""
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def bisector_normal(C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """The mirror normal (away from the camera) reflecting the camera ray to ``C`` onto ``D``."""
    C, D = np.asarray(C, float), np.asarray(D, float)
    v = -C / np.linalg.norm(C) + (D - C) / np.linalg.norm(D - C)
    return -v / np.linalg.norm(v)


@dataclass
class MirrorRig:
    """A camera, a display and an annular mirror on a board with printed lines (ground truth).

    camera: the camera model (K, distortion, image size).
    R_display, T_display: display pose, ``X_cam = R X_display + T`` (mm).
    display_size: ``(W, H)`` pixels; pitch_mm: pixel pitch.
    n, C: mirror normal (away from the camera) and rim centre (mm).
    radii: ``(outer, inner)`` rim radii, mm.
    line_segments: (K, 2, 2) printed line end points in the in-plane basis ``(e1, e2)``, mm.
    board_offset_mm: distance of the board behind the mirror surface.
    """

    camera: CameraModel
    R_display: np.ndarray
    T_display: np.ndarray
    display_size: tuple[int, int]
    pitch_mm: float
    n: np.ndarray
    C: np.ndarray
    radii: tuple[float, float]
    line_segments: np.ndarray = field(default_factory=cross_segments)
    board_offset_mm: float = 3.0

    @property
    def d(self) -> float:
        """Mirror offset ``d = n . C`` (mm)."""
        return float(self.n @ self.C)

    @property
    def pose_angle_deg(self) -> float:
        """Angle between the mirror normal and the optical axis, ``arccos |n_z|`` (degrees)."""
        return float(np.degrees(np.arccos(min(abs(self.n[2]), 1.0))))

    @property
    def R_world_plane(self) -> np.ndarray:
        """Object frame of the mirror and board (front ``-n`` towards the camera): ``[e1, -e2, -n]``."""
        e1, e2 = plane_basis(self.n)
        return np.column_stack([e1, -e2, -self.n])

    def plane_point(self, ab: np.ndarray, offset: float = 0.0) -> np.ndarray:
        """3D points (N, 3) of in-plane coordinates ``ab`` (N, 2), ``offset`` mm behind the mirror."""
        e1, e2 = plane_basis(self.n)
        return self.C + offset * self.n + ab[:, :1] * e1 + ab[:, 1:] * e2

    def display_points(self, mn: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3) of display pixels ``mn`` (N, 2) (column, row; may be fractional)."""
        X = np.c_[np.asarray(mn, float) * self.pitch_mm, np.zeros(len(mn))]
        return X @ self.R_display.T + self.T_display

    def to_dict(self) -> dict:
        """JSON-ready ground truth (mm, degrees in ``*_deg`` keys)."""
        return {
            "camera": self.camera.to_dict(),
            "R": self.R_display.tolist(),
            "T": self.T_display.tolist(),
            "rvec": rvec_from_R(self.R_display).tolist(),
            "display_size": list(self.display_size),
            "pitch_mm": self.pitch_mm,
            "mirror_normal": self.n.tolist(),
            "mirror_centre": self.C.tolist(),
            "mirror_distance_mm": self.d,
            "pose_angle_deg": self.pose_angle_deg,
            "radii_mm": list(self.radii),
            "line_segments_mm": np.asarray(self.line_segments).tolist(),
            "board_offset_mm": self.board_offset_mm,
        }


def protocol_camera() -> CameraModel:
    """The paper's simulated camera (§5.1): ``K = [720 0 320; 0 720 240; 0 0 1]``, 640x480, no
    distortion."""
    return CameraModel(PROTOCOL_K, np.zeros(5), (640, 480))


def reference_rig(pose: int, *, line_angle_deg: float = 25.0) -> MirrorRig:
    """The reference scene of spec §9.1, mirror pose ``pose`` in 0..4 (display 1366x768,
    p = 0.264 mm, radii 50/20 mm, the mirror reflecting the camera ray to C onto the display centre)."""
    R = R_from_rvec(PROTOCOL_RVEC)
    D = R @ np.array([0.264 * 1366 / 2, 0.264 * 768 / 2, 0.0]) + PROTOCOL_T
    C = REFERENCE_CENTRES[pose]
    return MirrorRig(
        protocol_camera(),
        R,
        PROTOCOL_T.copy(),
        (1366, 768),
        0.264,
        bisector_normal(C, D),
        C.copy(),
        (50.0, 20.0),
        cross_segments(line_angle_deg),
    )


def mirror_correspondences(
    rig: MirrorRig, step: int = 16, margin_mm: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Exact correspondences: every ``step``-th display pixel seen in the annulus (spec §9.1).

    A pixel is kept if its mirror image projects inside the image, the camera ray to it meets
    the mirror plane inside the annulus with ``margin_mm``, and that mirror point lies on the
    display's viewing side. Returns ``(display_px (N, 2) int (m, n), image_px (N, 2))``, the image
    points through the full camera model (with distortion).
    """
    W, H = rig.display_size
    mm, nn = np.meshgrid(np.arange(0, W, step), np.arange(0, H, step))
    mn = np.c_[mm.ravel(), nn.ravel()]
    Xr = rig.display_points(mn)
    n, d = rig.n, rig.d
    Xv = Xr - 2.0 * ((Xr @ n) - d)[:, None] * n
    ok = (Xr @ n < d) & (Xv[:, 2] > 1e-6)
    P = Xv * (d / (Xv @ n))[:, None]  # where the camera ray to X_v meets the mirror plane
    r = np.linalg.norm(P - rig.C, axis=1)
    ok &= (r >= rig.radii[1] + margin_mm) & (r <= rig.radii[0] - margin_mm)
    ok &= (P - Xr) @ rig.R_display[:, 2] < 0  # the mirror sees the display's front
    uv = np.full((len(mn), 2), np.nan)
    uv[ok] = rig.camera.project_camera_points(Xv[ok])
    w, h = rig.camera.image_size
    ok &= np.all(np.isfinite(uv), axis=1)
    ok[ok] &= (uv[ok, 0] >= 0) & (uv[ok, 0] <= w - 1) & (uv[ok, 1] >= 0) & (uv[ok, 1] <= h - 1)
    return mn[ok], uv[ok]


def rim_points(rig: MirrorRig, which: int, n_points: int | None = None) -> np.ndarray:
    """Exact image points (M, 2) of rim ``which`` (0 outer, 1 inner), uniform in angle; by default
    as many as the rim's image perimeter in pixels (spec §9.1)."""
    r = rig.radii[which]

    def proj(m: int) -> np.ndarray:
        th = 2 * np.pi * np.arange(m) / m
        ab = r * np.c_[np.cos(th), np.sin(th)]
        return rig.camera.project_camera_points(rig.plane_point(ab))

    if n_points is None:
        p = proj(720)
        n_points = round(float(np.sum(np.linalg.norm(np.roll(p, -1, 0) - p, axis=1))))
    return proj(n_points)


def line_points(rig: MirrorRig, n_points: int = 200) -> list[np.ndarray]:
    """Exact image points (n_points, 2) along each printed line (on the board)."""
    out = []
    s = np.linspace(0.0, 1.0, n_points)[:, None]
    for a, b in np.asarray(rig.line_segments, float):
        X = rig.plane_point(a + s * (b - a), rig.board_offset_mm)
        out.append(rig.camera.project_camera_points(X))
    return out


@dataclass
class MirrorFeatures:
    """Image measurements of a rig (pixels of the rig's camera, distorted if it has distortion).

    outer_px, inner_px: rim edge points (M, 2); line_px: points of each printed line;
    display_px: (N, 2) display pixel coordinates (m, n); image_px: (N, 2) their image points.
    """

    outer_px: np.ndarray
    inner_px: np.ndarray
    line_px: list[np.ndarray]
    display_px: np.ndarray
    image_px: np.ndarray


def synthetic_features(
    rig: MirrorRig, rng: np.random.Generator, sigma_px: float = 0.0, *, step: int = 16
) -> MirrorFeatures:
    """The rig's exact features with zero-mean Gaussian noise of ``sigma_px`` per coordinate on
    every image measurement: rim points, line points and correspondence image points."""
    outer, inner = rim_points(rig, 0), rim_points(rig, 1)
    lines = line_points(rig)
    mn, uv = mirror_correspondences(rig, step)

    def noisy(p: np.ndarray) -> np.ndarray:
        return p + rng.normal(0.0, sigma_px, p.shape) if sigma_px > 0 else p.copy()

    return MirrorFeatures(noisy(outer), noisy(inner), [noisy(p) for p in lines], mn.astype(float), noisy(uv))


def rig_is_valid(
    rig: MirrorRig,
    *,
    margin_px: float = 5.0,
    min_line_px: float = 100.0,
    min_correspondences: int = 200,
    step: int = 16,
) -> bool:
    """True if both rims lie inside the image with ``margin_px``, every printed line shows at
    least ``min_line_px`` of its length inside the image, and at least ``min_correspondences``
    display pixels (every ``step``-th) are seen in the annulus."""
    w, h = rig.camera.image_size

    def inside(p: np.ndarray, m: float) -> np.ndarray:
        return (p[:, 0] >= m) & (p[:, 0] <= w - 1 - m) & (p[:, 1] >= m) & (p[:, 1] <= h - 1 - m)

    for k in (0, 1):
        p = rim_points(rig, k, 180)
        if not np.all(np.isfinite(p)) or not inside(p, margin_px).all():
            return False
    for p in line_points(rig, 100):
        q = p[inside(p, 2.0)]
        if len(q) < 2 or np.linalg.norm(q[-1] - q[0]) < min_line_px:
            return False
    return len(mirror_correspondences(rig, step)[0]) >= min_correspondences


def random_protocol_rig(
    rng: np.random.Generator,
    *,
    pose_angle_deg: tuple[float, float] = (20.0, 58.0),
    centre_z_mm: tuple[float, float] = (260.0, 380.0),
    accept: Callable[[MirrorRig], bool] | None = None,
    max_tries: int = 2000,
) -> MirrorRig:
    """A random valid mirror pose for the paper's simulation (§5.1, spec §7.1).

    The camera and display are the protocol's (640x480, ``K`` of §5.1, display 1366x768,
    p = 0.264 mm at rvec (1.1014, 1.3172, 1.2185), T = (100, 100, 100) mm), radii 50/20 mm.
    The mirror centre is drawn in ``(+-40, +-40, centre_z_mm)`` mm (by default the span of the
    spec's reference poses, 260-380 mm) and its normal reflects the
    camera ray to the centre onto a random point of the display's central 60 %; the printed
    cross has a random orientation. A pose is kept if its pose angle is in ``pose_angle_deg``,
    :func:`rig_is_valid` holds and ``accept(rig)`` (optional) is true.
    """
    R = R_from_rvec(PROTOCOL_RVEC)
    cam = protocol_camera()
    W, H = 1366, 768
    for _ in range(max_tries):
        C = np.array([rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(*centre_z_mm)])
        aim = R @ np.array([rng.uniform(0.2, 0.8) * W, rng.uniform(0.2, 0.8) * H, 0.0]) * 0.264 + PROTOCOL_T
        n = bisector_normal(C, aim)
        rig = MirrorRig(
            cam,
            R,
            PROTOCOL_T.copy(),
            (W, H),
            0.264,
            n,
            C,
            (50.0, 20.0),
            cross_segments(rng.uniform(0.0, 180.0)),
        )
        if not pose_angle_deg[0] <= rig.pose_angle_deg <= pose_angle_deg[1]:
            continue
        if rig_is_valid(rig) and (accept is None or accept(rig)):
            return rig
    raise RuntimeError("no valid random mirror pose found")  # pragma: no cover - generous tries


LAB_DISPLAY_CENTRE = np.array([0.0, -380.0, 320.0])  # mm: above the camera, ~0.5 m away, out of view
LAB_MIRROR_AIM = np.array([0.0, 0.0, 400.0])  # the display faces this point


def lab_display_pose(
    display_size: tuple[int, int] = (1280, 1024), pitch_mm: float = 0.264
) -> tuple[np.ndarray, np.ndarray]:
    """The simulated lab's display pose ``(R, T)``: centred at :data:`LAB_DISPLAY_CENTRE`, facing
    :data:`LAB_MIRROR_AIM`, its rows horizontal (x along the camera's x)."""
    z = LAB_MIRROR_AIM - LAB_DISPLAY_CENTRE  # into the screen, away from its viewer
    z /= -np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    W, H = display_size
    return R, LAB_DISPLAY_CENTRE - R @ np.array([(W - 1) * pitch_mm / 2, (H - 1) * pitch_mm / 2, 0.0])


def lab_rig(
    pose_angle_deg: float,
    *,
    x_mm: float = 0.0,
    line_angle_deg: float = 25.0,
    camera: CameraModel | None = None,
    display_size: tuple[int, int] = (1280, 1024),
    pitch_mm: float = 0.264,
    radii: tuple[float, float] = (47.498, 12.5),
) -> MirrorRig:
    """A mirror pose of the simulated lab (camera :func:`~labtool.sim.datasets.default_camera`,
    1280x960; a 1280x1024 display of pitch 0.264 mm about 0.5 m away, out of view; a hard-disk
    platter, radii 47.498/12.5 mm) with the given pose angle (about 20 to 54 degrees).

    The mirror centre moves along ``(x_mm, -150 + 230 t, 500 - 200 t)`` mm, ``t`` found by
    bisection, and its normal reflects the camera ray to the centre onto the display centre.
    """
    from .datasets import default_camera

    cam = camera or default_camera()
    R, T = lab_display_pose(display_size, pitch_mm)

    def rig_at(t: float) -> MirrorRig:
        C = np.array([x_mm, -150.0 + 230.0 * t, 500.0 - 200.0 * t])
        return MirrorRig(
            cam,
            R,
            T,
            display_size,
            pitch_mm,
            bisector_normal(C, LAB_DISPLAY_CENTRE),
            C,
            radii,
            cross_segments(line_angle_deg),
        )

    lo, hi = -0.3, 1.2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rig_at(mid).pose_angle_deg < pose_angle_deg:
            lo = mid
        else:
            hi = mid
    return rig_at(0.5 * (lo + hi))
