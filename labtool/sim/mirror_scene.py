"""The simulated display-mirror lab: scene, Gray-code frame sets and their ground truth.

:func:`build_mirror_scene` turns a :class:`~labtool.sim.mirror_rig.MirrorRig` into a
:class:`~labtool.sim.scene.Scene` (display, annular mirror, board with lines) rendered by the
ordinary ray caster. :func:`synthesize_mirror_frames` renders the whole Gray-code frame set
(:mod:`labtool.patterns.graycode` order) and :func:`render_mirror_frames` writes it to a folder
with ``camera.json`` and ``truth.json`` for ``labtool calibrate display-mirror``.

Why the frame set is synthesised rather than ray-cast per frame: the display is emissive, so
the radiance it sends along a camera sub-sample ray does not depend on the rest of the scene,
and through a planar mirror each sub-sample ray ends on one fixed display pixel whatever is
shown. The radiance of a frame is therefore *exactly* the black-display radiance plus
``gain * (emission(value) - emission(0))`` at the display pixel each sub-sample sees, ``gain``
the product of the reflectivities on the path. The black frame is ray cast once with the usual
adaptive supersampling; the sub-sample-to-display-pixel map is ray cast once at full
supersampling (float64) over the pixels that see the display; every frame then gets the same
optical blur, pixel integration, noise and quantisation as :func:`labtool.sim.render.expose`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..models.camera import CameraModel
from ..patterns import graycode
from .display import Display
from .mirror import AnnularMirror, LineBoard
from .mirror_rig import MirrorRig
from .render import RenderSettings, camera_rays, render_radiance
from .scene import PlanarObject, Scene


def build_mirror_scene(
    rig: MirrorRig,
    *,
    board_size_mm: tuple[float, float] = (600.0, 600.0),
    reflectivity: float = 0.9,
    background: float = 0.08,
    extra: list[PlanarObject] | None = None,
) -> Scene:
    """The rig as a scene in the camera frame: ``"display"`` (black), ``"mirror"`` and ``"board"``.

    ``background`` is the radiance of rays that hit nothing (a dim lab); ``extra`` objects
    (occluders) are added in front.
    """
    R = rig.R_world_plane
    seg = np.asarray(rig.line_segments, float) * np.array([1.0, -1.0])  # (e1, e2) -> (x, y) of [e1, -e2]
    display = Display.at_pose(
        "display", rig.R_display, rig.T_display, resolution=rig.display_size, pitch_mm=rig.pitch_mm
    )
    mirror = AnnularMirror(
        "mirror", R, rig.C, outer_radius=rig.radii[0], inner_radius=rig.radii[1], reflectivity=reflectivity
    )
    board = LineBoard("board", R, rig.C + rig.board_offset_mm * rig.n, size_mm=board_size_mm, segments=seg)
    return Scene(objects=[*(extra or []), mirror, board, display], background=background)


def _nearest(scene: Scene, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    best = np.full(len(d), np.inf)
    who = np.full(len(d), -1)
    xy = np.zeros((len(d), 2))
    for k, obj in enumerate(scene.objects):
        s, h = obj.intersect(o, d)
        c = s < best
        best[c], who[c], xy[c] = s[c], k, h[c]
    return best, who, xy


def display_pixel_map(
    scene: Scene, camera: CameraModel, uv: np.ndarray, max_bounces: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Which display pixel each camera ray sees, in float64, following mirror reflections.

    Parameters: ``uv`` (N, 2) camera pixel positions (camera at the world origin).
    Returns ``(index (N,) int64, gain (N,))``: the row-major display pixel index ``n W + m``
    (-1 where the ray does not end on the display's active area) and the product of the
    reflectivities along the path.
    """
    disp = next(o for o in scene.objects if isinstance(o, Display))
    d = camera_rays(camera, np.asarray(uv, float))
    o: np.ndarray = np.zeros(3)
    idx = np.full(len(d), -1, np.int64)
    gain = np.ones(len(d))
    alive = np.flatnonzero(np.isfinite(d[:, 0]))
    d = d[alive]
    for _ in range(max_bounces + 1):
        if alive.size == 0:
            break
        s, who, xy = _nearest(scene, o, d)
        next_alive, next_o, next_d = [], [], []
        for k, obj in enumerate(scene.objects):
            sel = np.flatnonzero(who == k)
            if sel.size == 0:
                continue
            if obj is disp:
                m, n, active = disp.pixel_indices(xy[sel])
                idx[alive[sel[active]]] = n[active] * disp.resolution[0] + m[active]
            elif isinstance(obj, AnnularMirror):
                oi = o if o.ndim == 1 else o[sel]
                hit, dr = obj.reflect(oi, d[sel], s[sel])
                gain[alive[sel]] *= obj.reflectivity
                next_alive.append(alive[sel])
                next_o.append(hit)
                next_d.append(dr)
        if not next_alive:
            break
        alive = np.concatenate(next_alive)
        o, d = np.concatenate(next_o), np.concatenate(next_d)
    return idx, gain


def _display_region(scene: Scene, camera: CameraModel) -> tuple[int, int, int, int] | None:
    """Pixel box ``(r0, r1, c0, c1)`` that can see the display: the union of the image bounding
    boxes of the mirrors' outer rims and of the display itself (camera at the origin), or None."""
    pts = []
    for obj in scene.objects:
        if isinstance(obj, AnnularMirror):
            th = np.linspace(0, 2 * np.pi, 128, endpoint=False)
            xy = obj.outer_radius * np.c_[np.cos(th), np.sin(th)]
        elif isinstance(obj, Display):
            w, h = obj.resolution
            p = obj.pitch_mm
            xy = np.array([[-0.5, 0.5], [w - 0.5, 0.5], [w - 0.5, -(h - 0.5)], [-0.5, -(h - 0.5)]]) * p
        else:
            continue
        X = np.c_[xy, np.zeros(len(xy))] @ obj.R_world_obj.T + obj.t_world_obj
        if np.all(X[:, 2] > 1e-6):
            pts.append(camera.project_camera_points(X))
        elif np.any(X[:, 2] > 1e-6):  # straddles the camera plane: no bounded image box
            pts.append(np.array([[0.0, 0.0], np.asarray(camera.image_size, float) - 1]))
    if not pts:
        return None
    P = np.concatenate(pts)
    w, h = camera.image_size
    c0, r0 = np.floor(np.nanmin(P, axis=0)).astype(int) - 3
    c1, r1 = np.ceil(np.nanmax(P, axis=0)).astype(int) + 4
    r0, r1, c0, c1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
    return (r0, r1, c0, c1) if r1 > r0 and c1 > c0 else None


@dataclass
class MirrorFrames:
    """A rendered Gray-code frame set with its ground truth.

    frames: ``graycode.frame_count(W, H)`` images (H_cam, W_cam) in the frame-set order.
    rig: the ground truth; settings: the render settings.
    """

    frames: list[np.ndarray]
    rig: MirrorRig
    settings: RenderSettings


def _jittered_offsets(ss: int, n_pixels: int, rng: np.random.Generator) -> np.ndarray:
    """Stratified sub-sample positions (n_pixels, ss*ss, 2) relative to each pixel centre: one
    uniformly jittered sample in each cell (column i, row j) of an ss x ss grid, index ``j ss + i``
    (the layout of the supersampled image rows ``row ss + j`` and columns ``col ss + i``)."""
    j, i = np.divmod(np.arange(ss * ss), ss)
    u = rng.random((n_pixels, ss * ss, 2))
    return np.stack([(i + u[..., 0]) / ss - 0.5, (j + u[..., 1]) / ss - 0.5], axis=-1)


def _blur_integrate(hi: np.ndarray, ss: int, blur_px: float) -> np.ndarray:
    """Optical blur and pixel integration of a supersampled radiance image (as in ``expose``)."""
    import cv2

    img = hi
    if blur_px > 0:
        sigma = blur_px * ss
        k = int(2 * np.ceil(4 * sigma) + 1)
        img = cv2.GaussianBlur(img, (k, k), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)
    h, w = img.shape[0] // ss, img.shape[1] // ss
    return img.reshape(h, ss, w, ss).mean(axis=(1, 3), dtype=np.float64)


def _quantise(
    grey: np.ndarray,
    settings: RenderSettings,
    rng: np.random.Generator,
    shading: np.ndarray | None = None,
    response: Callable[[np.ndarray], np.ndarray] | None = None,
) -> np.ndarray:
    grey = grey.astype(np.float32)
    if shading is not None:
        grey = grey * np.asarray(shading, np.float32)
    if response is not None:  # a camera response on linear values normalised to [0, 1]
        lin = np.clip(grey / np.float32(255.0), 0.0, 1.0)
        grey = np.float32(255.0) * np.asarray(response(lin), np.float32)
    if settings.noise_grey > 0:
        grey += np.float32(settings.noise_grey) * rng.standard_normal(grey.shape, dtype=np.float32)
    if settings.bit_depth == 16:
        return np.clip(np.rint(grey * 257.0), 0, 65535).astype(np.uint16)
    return np.clip(np.rint(grey), 0, 255).astype(np.uint8)


def srgb_oetf(L: np.ndarray) -> np.ndarray:
    """The sRGB encoding of linear values ``L`` in [0, 1]."""
    L = np.clip(L, 0.0, 1.0)
    return np.where(L <= 0.0031308, 12.92 * L, 1.055 * np.power(L, 1 / 2.4) - 0.055)


def synthesize_mirror_frames(
    rig: MirrorRig,
    settings: RenderSettings = RenderSettings(),
    rng: np.random.Generator | None = None,
    *,
    display_images: list[np.ndarray] | None = None,
    scene: Scene | None = None,
    shading: np.ndarray | None = None,
    response: Callable[[np.ndarray], np.ndarray] | None = None,
) -> MirrorFrames:
    """Render the frames the camera captures while the display shows ``display_images``
    (default: the Gray-code frame set of the rig's display), exactly as the ray caster would
    (see the module doc). The camera sits at the world origin.

    ``shading`` (H, W), optional: a gain on the linear image (uneven lighting, vignetting);
    ``response``, optional: the camera response applied to the linear image normalised to
    [0, 1] (e.g. :func:`srgb_oetf`) before noise and quantisation."""
    return synthesize_mirror_frame_sets(
        rig, settings, rng, [response], display_images=display_images, scene=scene, shading=shading
    )[0]


def synthesize_mirror_frame_sets(
    rig: MirrorRig,
    settings: RenderSettings = RenderSettings(),
    rng: np.random.Generator | None = None,
    responses: Sequence[Callable[[np.ndarray], np.ndarray] | None] = (None,),
    *,
    display_images: list[np.ndarray] | None = None,
    scene: Scene | None = None,
    shading: np.ndarray | None = None,
) -> list[MirrorFrames]:
    """:func:`synthesize_mirror_frames` under several camera ``responses`` at the cost of one
    render: the same scene, sub-sample jitter, blur and shading (the linear image is shared),
    each response's frames with their own noise draw. Returns one :class:`MirrorFrames` per
    response, in order (``None``: linear)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    scene = scene or build_mirror_scene(rig)
    disp = next(o for o in scene.objects if isinstance(o, Display))
    disp.show(np.zeros(disp.shape, np.uint8))
    cam = rig.camera
    ss = settings.supersample
    w, h = cam.image_size
    base_hi = render_radiance(scene, cam, np.eye(3), np.zeros(3), ss)
    base = _blur_integrate(base_hi, ss, settings.blur_px) * settings.exposure
    # pixels that see the display: centre rays over the candidate region, dilated by the blur
    # reach and one pixel
    seen = np.zeros((h, w), bool)
    box = _display_region(scene, cam)
    if box is not None:
        br0, br1, bc0, bc1 = box
        uu, vv = np.meshgrid(np.arange(bc0, bc1, dtype=float), np.arange(br0, br1, dtype=float))
        idx_c, _ = display_pixel_map(scene, cam, np.c_[uu.ravel(), vv.ravel()])
        seen[br0:br1, bc0:bc1] = (idx_c >= 0).reshape(br1 - br0, bc1 - bc0)
    if seen.any():
        pad = int(np.ceil(4 * settings.blur_px)) + 2
        rows, cols = np.nonzero(seen)
        r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)
        c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)
        near = seen.copy()
        for _ in range(2):  # partially covered pixels next to the ones whose centre sees it
            near[1:] |= near[:-1].copy()
            near[:-1] |= near[1:].copy()
            near[:, 1:] |= near[:, :-1].copy()
            near[:, :-1] |= near[:, 1:].copy()
        pr, pc = np.nonzero(near)
        offs = _jittered_offsets(ss, len(pr), rng)
        sub = (np.c_[pc, pr][:, None, :].astype(float) + offs).reshape(-1, 2)
        idx, gain = display_pixel_map(scene, cam, sub)
        hit = np.flatnonzero(idx >= 0)
        idx, gain = idx[hit], (gain[hit] * settings.exposure).astype(np.float32)
        # position of each sub-sample in the cropped supersampled image
        ph, pw = r1 - r0, c1 - c0
        pix, s_ = np.divmod(hit, ss * ss)
        sr, sc = np.divmod(s_, ss)
        flat = ((pr[pix] - r0) * ss + sr) * (pw * ss) + (pc[pix] - c0) * ss + sc
    images = display_images if display_images is not None else graycode.patterns(*rig.display_size)
    frames: list[list[np.ndarray]] = [[] for _ in responses]
    zero = disp.emission(0.0)
    for img in images:
        grey = base.copy()
        if seen.any():
            val = np.asarray(img).reshape(-1)
            val = val / 255.0 if val.dtype.kind in "ui" else val
            delta = np.zeros(ph * ss * pw * ss, np.float32)
            delta[flat] = gain * (disp.emission(val[idx]) - zero)
            grey[r0:r1, c0:c1] += _blur_integrate(delta.reshape(ph * ss, pw * ss), ss, settings.blur_px)
        for out, response in zip(frames, responses, strict=True):
            out.append(_quantise(grey, settings, rng, shading, response))
    return [MirrorFrames(f, rig, settings) for f in frames]


def render_mirror_frames(
    out_dir: str | Path,
    rig: MirrorRig,
    settings: RenderSettings = RenderSettings(),
    seed: int = 0,
) -> MirrorFrames:
    """Write the rig's Gray-code frame set as ``frame_000.png`` (black), ``frame_001.png`` (white),
    then the column bits MSB first each followed by its inverse, then the rows; plus
    ``camera.json`` (the camera model as ``labtool calibrate`` writes it) and ``truth.json``
    (:meth:`MirrorRig.to_dict` with the render settings and seed). Returns the frames."""
    from ..imageio import write_image_atomic

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frames = synthesize_mirror_frames(rig, settings, np.random.default_rng(seed))
    for i, f in enumerate(frames.frames):
        write_image_atomic(out / f"frame_{i:03d}.png", f)
    (out / "camera.json").write_text(json.dumps(rig.camera.to_dict(), indent=2))
    truth = rig.to_dict()
    truth.update(
        {
            "seed": seed,
            "blur_px": settings.blur_px,
            "noise_grey": settings.noise_grey,
            "supersample": settings.supersample,
            "n_frames": len(frames.frames),
        }
    )
    (out / "truth.json").write_text(json.dumps(truth, indent=2))
    return frames
