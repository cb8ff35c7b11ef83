"""The independent imaging pipeline (labtool.sim.imaging) against analytic expectations."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from labtool.geometry.rotations import look_at
from labtool.models import CameraModel
from labtool.patterns.dodecagon import dodecagon_layout, regular_polygon_vertices
from labtool.patterns.layout import Disc, Layout, Polygon
from labtool.sim.imaging import (
    CONDITIONS,
    PrintSettings,
    SensorSettings,
    defocus_kernel,
    expose,
    gaussian_kernel,
    kernel_moments,
    lens_kernel,
    make_scene,
    motion_kernel,
    print_layout,
    render_view,
    render_views,
    response,
    roundtrip_error_px,
    srgb_oetf,
)

FRONTO = np.diag([1.0, -1.0, -1.0])  # target x = camera x, target y = -camera y, +Z faces the camera


def _camera(f: float = 400.0, size: tuple[int, int] = (320, 240), dist=(0, 0, 0, 0, 0)) -> CameraModel:
    w, h = size
    return CameraModel([[f, 0, w / 2 - 0.37], [0, f, h / 2 + 0.21], [0, 0, 1]], dist, size)


def _hexagon_layout(radius: float = 30.0, offset=(3.3, -2.1), phase: float = 0.37) -> Layout:
    V = regular_polygon_vertices(radius, 6, phase) + np.asarray(offset)
    return Layout("hexagon", (120.0, 100.0), (60.0, 50.0), (Polygon(V),), features={"vertices": V})


def _polygon_area_centroid(P: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = P[:, 0], P[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    A = 0.5 * cross.sum()
    return abs(A), np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * A)


def _ink_weight(img: np.ndarray, mask: np.ndarray, cond) -> np.ndarray:
    """Per-pixel ink fraction inside ``mask`` of an ``ideal``-style linear image."""
    s, p = cond.sensor, cond.printing
    full = 65535.0 if img.dtype == np.uint16 else 1.0
    bright, dark = s.exposure * p.paper_reflectance * full, s.exposure * p.ink_reflectance * full
    return np.where(mask, (bright - img.astype(np.float64)) / (bright - dark), 0.0)


def test_polygon_area_ideal_fronto_parallel():
    cam = _camera(f=400.0)
    D = 400.0 / 1.137  # 1.137 px per mm
    layout = _hexagon_layout()
    cond = CONDITIONS["ideal"]
    frame = render_view(layout, cam, FRONTO, np.array([0.0, 0.0, D]), cond, np.random.default_rng(0))
    assert frame.image.dtype == np.uint16 and frame.in_image
    P = frame.features_px["vertices"]
    area, _ = _polygon_area_centroid(P)
    mask = np.zeros(frame.image.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.rint(P).astype(np.int32), 1)
    mask = cv2.dilate(mask, np.ones((9, 9), np.uint8)).astype(bool)
    measured = _ink_weight(frame.image, mask, cond).sum()
    assert abs(measured / area - 1) < 0.005, (measured, area)
    assert abs(area - 1.5 * np.sqrt(3) * (30.0 * 1.137) ** 2) < 1e-6 * area


def test_ink_spread_grows_rendered_area():
    # an offset polygon's area is A + P s + pi s^2 (rounded corners): 1.16 % for this hexagon
    cam = _camera(f=400.0)
    D = 400.0 / 1.137
    s = 0.15
    cond = CONDITIONS["ideal"].with_(printing={"ink_spread_mm": s})
    t = np.array([0.0, 0.0, D])
    frame = render_view(_hexagon_layout(), cam, FRONTO, t, cond, np.random.default_rng(0))
    mask = np.zeros(frame.image.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.rint(frame.features_px["vertices"]).astype(np.int32), 1)
    mask = cv2.dilate(mask, np.ones((9, 9), np.uint8)).astype(bool)
    measured_mm2 = _ink_weight(frame.image, mask, cond).sum() / 1.137**2
    expected = 1.5 * np.sqrt(3) * 30.0**2 + 6 * 30.0 * s + np.pi * s**2
    assert abs(measured_mm2 / expected - 1) < 0.001, (measured_mm2, expected)


@pytest.mark.parametrize("spread", [0.15, -0.15, 0.0])
def test_ink_spread_grows_disc_radius(spread):
    shapes = (Disc((0.3, -0.2), 10.0), Disc((0.0, 0.0), 17.0, 14.0))
    layout = Layout("disc", (40.0, 40.0), (20.0, 20.0), shapes)
    p = PrintSettings(texel_mm=0.05, ink_spread_mm=spread)
    sheet = print_layout(layout, p, np.random.default_rng(0))
    dark = sheet.reflectance < 0.5 * (p.ink_reflectance + p.paper_reflectance)
    # the inner disc: everything within 12 mm of the centre
    g = sheet.grid
    X, Y = g.centres(slice(0, g.shape[0]), slice(0, g.shape[1]))
    r = np.hypot(X, Y)
    r_disc = np.sqrt(dark[r < 12.0].sum() * g.texel_mm**2 / np.pi)
    assert abs(r_disc - (10.0 + spread)) < 0.02
    # the ring: its area is pi ((17 + s)^2 - (14 - s)^2)
    ring = dark[r >= 12.0].sum() * g.texel_mm**2
    assert abs(ring - np.pi * ((17 + spread) ** 2 - (14 - spread) ** 2)) < 0.02 * 2 * np.pi * 31
    # the exact coverage integrates to the same area
    assert abs(sheet.coverage[r < 12.0].sum() * g.texel_mm**2 - np.pi * (10 + spread) ** 2) < 0.02


@pytest.mark.parametrize(
    "kind,gamma", [("linear", 2.2), ("srgb", 2.2), ("gamma", 1.8), ("gamma", 2.4), ("scurve", 2.2)]
)
def test_response_curves(kind, gamma):
    x = np.linspace(0.0, 1.0, 4001)
    y = response(x, kind, gamma)
    assert np.all(np.diff(y) > 0)
    assert abs(y[0]) < 1e-12 and abs(y[-1] - 1) < 1e-12
    if kind == "gamma":
        assert np.allclose(response(np.array([0.25]), kind, gamma), 0.25 ** (1 / gamma))


def test_srgb_matches_standard():
    x = np.array([0.0, 0.002, 0.0031308, 0.01, 0.18, 0.5, 1.0])
    ref = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    assert np.allclose(srgb_oetf(x), ref, atol=1e-12)
    assert abs(srgb_oetf(np.array(0.18)) - 0.46135612950044164) < 1e-9
    assert abs(srgb_oetf(np.array(0.5)) - 0.7353569830524495) < 1e-9


@pytest.mark.parametrize("step", [1.0, 1.0 / 3.0])
def test_psf_kernels_normalised(step):
    kernels = [
        gaussian_kernel(0.7, step),
        gaussian_kernel(1.5, step),
        defocus_kernel(2.0, step),
        motion_kernel(5.0, 30.0, step),
        lens_kernel(0.9, 0.6, 35.0, step),
    ]
    for k in kernels:
        assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
        assert abs(float(k.sum(dtype=np.float64)) - 1) < 1e-5
        assert k.min() >= 0
    mean, cov = kernel_moments(gaussian_kernel(1.5, step), step)
    assert np.allclose(mean, 0, atol=1e-9) and np.allclose(np.diag(cov), 1.5**2, rtol=0.02)
    mean, _ = kernel_moments(lens_kernel(0.9, 0.6, 35.0, step), step)
    assert np.allclose(mean, 0, atol=0.02)  # centred: the PSF's mean is the geometric image point
    _, cov = kernel_moments(defocus_kernel(2.0, step), step)
    # uniform disc: r^2 / 4 per axis, plus the cell-area anti-aliasing (step^2 / 12)
    assert np.allclose(np.diag(cov), 2.0**2 / 4 + step**2 / 12, rtol=0.05)


@pytest.mark.parametrize("length,angle", [(5.0, 30.0), (8.0, -70.0), (3.0, 0.0)])
def test_motion_kernel_length(length, angle):
    step = 0.25
    mean, cov = kernel_moments(motion_kernel(length, angle, step), step)
    d = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    n = np.array([-d[1], d[0]])
    assert np.allclose(mean, 0, atol=0.01)
    # a uniform segment of length L has variance L^2 / 12 along it (+ splatting, < step^2 / 6)
    assert abs(d @ cov @ d - length**2 / 12) < 0.02 * length**2 / 12 + step**2 / 6
    assert n @ cov @ n < step**2 / 3


def test_output_types_and_ranges():
    rng = np.random.default_rng(1)
    irr = np.tile(np.linspace(0.0, 1.3, 200, dtype=np.float32), (50, 1))
    base = {"full_well_e": 5000.0, "read_noise": 0.003}
    img = expose(irr, SensorSettings(output="uint8", **base), rng)
    assert img.dtype == np.uint8 and img.max() == 255 and img.min() == 0
    img = expose(irr, SensorSettings(output="uint12", **base), rng)
    assert img.dtype == np.uint16 and img.max() == 4095 and img.min() == 0
    img = expose(irr, SensorSettings(output="uint16", **base), rng)
    assert img.dtype == np.uint16 and img.max() == 65535
    img = expose(irr, SensorSettings(output="float32", **base), rng)
    assert img.dtype == np.float32 and img.min() >= 0 and img.max() <= 1
    img = expose(irr, SensorSettings(output="uint8", jpeg_quality=60, response="srgb"), rng)
    assert img.dtype == np.uint8 and img.shape == irr.shape
    with pytest.raises(ValueError):
        SensorSettings(output="uint16", jpeg_quality=80)


@pytest.mark.parametrize("name,dtype,top", [("bit12", np.uint16, 4095), ("float", np.float32, 1.0),
                                            ("jpeg60", np.uint8, 255), ("bit16", np.uint16, 65535)])
def test_rendered_output_types(name, dtype, top):
    cam = _camera(f=400.0)
    frame = render_view(_hexagon_layout(), cam, FRONTO, np.array([0.0, 0.0, 420.0]), name,
                        np.random.default_rng(2))
    assert frame.image.dtype == dtype and frame.image.shape == (240, 320)
    assert frame.image.max() <= top and frame.image.min() >= 0
    assert frame.image.max() > 0.5 * top * CONDITIONS[name].sensor.exposure  # the paper is bright


@pytest.mark.parametrize("dist", [(0.0, 0.0, 0.0, 0.0, 0.0), (-0.2, 0.05, 1e-3, -1e-3, 0.0)])
def test_dodecagon_centroid_matches_truth(dist):
    cam = _camera(f=300.0, dist=dist)
    C = 300.0 * np.array([np.sin(np.radians(6.0)), 0.0, np.cos(np.radians(6.0))])
    R, t = look_at(C, np.array([1.7, -2.3, 0.0]), roll=0.3)
    layout = dodecagon_layout(80.0)
    cond = CONDITIONS["ideal"].with_(scene={"desk_margin_mm": 50.0})
    frame = render_view(layout, cam, R, t, cond, np.random.default_rng(3))
    assert frame.in_image
    # the projected outline: the truth vertices and, densely, the sides between them (curved by
    # the lens distortion); the dark region's centroid is this outline's area centroid
    V = layout.features["vertices"]
    s = np.linspace(0.0, 1.0, 100, endpoint=False)[:, None]
    outline = np.vstack([V[k] + s * (V[(k + 1) % 12] - V[k]) for k in range(12)])
    P = cam.project(np.c_[outline, np.zeros(len(outline))], R, t)
    assert np.allclose(P[::100], frame.features_px["vertices"])
    area, c_truth = _polygon_area_centroid(P)
    mask = np.zeros(frame.image.shape, np.uint8)
    cv2.fillPoly(mask, [np.rint(P).astype(np.int32)], 1)
    mask = cv2.dilate(mask, np.ones((7, 7), np.uint8)).astype(bool)
    w = _ink_weight(frame.image, mask, cond)
    v, u = np.mgrid[: w.shape[0], : w.shape[1]]
    c_img = np.array([(w * u).sum(), (w * v).sum()]) / w.sum()
    assert np.hypot(*(c_img - c_truth)) < 0.05, (c_img, c_truth)  # measured 1e-3 px
    assert abs(w.sum() / area - 1) < 0.002


def test_ray_grid_roundtrip():
    cam = _camera(f=350.0, dist=(-0.25, 0.08, 1e-3, -5e-4, 0.0))
    assert roundtrip_error_px(cam, 3) < 1e-4
    assert roundtrip_error_px(_camera(f=350.0), 2) < 1e-4


def test_determinism_and_pose_validity():
    cam = _camera(f=350.0, dist=(-0.1, 0.0, 0.0, 0.0, 0.0))
    layout = _hexagon_layout()
    cond = CONDITIONS["linear"].with_(scene={"desk_margin_mm": 80.0})
    a = render_views(layout, cam, 2, seed=5, conditions=cond)
    b = render_views(layout, cam, 2, seed=5, conditions=cond)
    c = render_views(layout, cam, 2, seed=6, conditions=cond)
    for fa, fb in zip(a, b, strict=True):
        assert np.array_equal(fa.image, fb.image)
        assert np.array_equal(fa.R, fb.R)
    assert not np.allclose(a[0].R, c[0].R)
    for f in a + c:
        # the protocol's tilt is the camera centre's; the look-at jitter adds a few degrees
        assert f.in_image and 10.0 <= f.tilt_deg <= 66.0
        assert float(f.R[:, 2] @ f.t) < 0  # the printed side faces the camera
        P = f.features_px["vertices"]
        assert np.all(P >= 10) and np.all(np.array([319.0, 239.0]) - 10 >= P)
        width = np.ptp(P[:, 0])
        assert 0.1 * 320 < width < 0.75 * 320
    # the same seed draws the same poses under other conditions
    d = render_views(layout, cam, 2, seed=5, conditions=cond.with_(sensor={"response": "srgb"}))
    assert np.array_equal(a[1].t, d[1].t)


def test_decoys_stay_off_the_sheet_and_occluder_covers_pattern():
    layout = _hexagon_layout()
    desk = CONDITIONS["desk"].with_(scene={"desk_margin_mm": 200.0})
    scene = make_scene(layout, desk, np.random.default_rng(7))
    assert len(scene.decoys) >= 5
    b = scene.sheet.bounds
    for s in scene.decoys:
        V = np.asarray(s.vertices) if isinstance(s, Polygon) else np.asarray(s.centre) + s.radius * np.array(
            [[1, 0], [-1, 0], [0, 1], [0, -1], [0.7, 0.7], [-0.7, 0.7], [0.7, -0.7], [-0.7, -0.7]]
        )
        inside = (V[:, 0] > b[0]) & (V[:, 0] < b[2]) & (V[:, 1] > b[1]) & (V[:, 1] < b[3])
        assert not inside.any()
    cam = _camera(f=400.0)
    t = np.array([0.0, 0.0, 420.0])
    cond = CONDITIONS["occluded"].with_(scene={"desk_margin_mm": 60.0})
    frame = render_view(layout, cam, FRONTO, t, cond, np.random.default_rng(8))
    assert frame.occluded["vertices"].sum() >= 1


def test_rays_missing_the_plane_see_the_wall():
    cam = _camera(f=300.0)
    C = 500.0 * np.array([np.sin(np.radians(84.0)), 0.0, np.cos(np.radians(84.0))])
    R, t = look_at(C, np.zeros(3))
    cond = CONDITIONS["ideal"]
    frame = render_view(_hexagon_layout(), cam, R, t, cond, np.random.default_rng(0))
    Hinv = np.linalg.inv(np.c_[R[:, 0], R[:, 1], t])
    v, u = np.mgrid[:240, :320]
    xy = cam.pixels_to_normalised(np.stack([u, v], axis=-1).astype(float))
    w = xy[..., 0] * Hinv[2, 0] + xy[..., 1] * Hinv[2, 1] + Hinv[2, 2]  # 1 / depth of the plane hit
    miss = w < -1e-3
    assert 0.1 < miss.mean() < 0.9
    wall = cond.scene.wall_reflectance * cond.sensor.exposure * 65535
    assert np.all(np.abs(frame.image[miss].astype(float) - wall) <= 1)
    assert np.abs(frame.image[w > 1e-3].astype(float) - wall).max() > 1000  # the desk and sheet


@pytest.mark.parametrize("name", sorted(CONDITIONS))
def test_every_preset_renders(name):
    cond = CONDITIONS[name].with_(scene={"desk_margin_mm": 60.0, "n_decoys": 3})
    cam = _camera(f=200.0, size=(160, 120))
    frame = render_view(_hexagon_layout(), cam, FRONTO, np.array([0.0, 0.0, 420.0]), cond,
                        np.random.default_rng(4))
    img = frame.image
    top = {"uint8": 255, "uint12": 4095, "uint16": 65535, "float32": 1.0}[cond.sensor.output]
    assert img.shape == (120, 160) and np.all(np.isfinite(img))
    assert img.dtype == (np.float32 if cond.sensor.output == "float32" else
                         np.uint8 if cond.sensor.output == "uint8" else np.uint16)
    assert img.min() >= 0 and img.max() <= top
    # the hexagon's centre is dark and the paper next to it bright
    c = np.rint(frame.features_px["vertices"].mean(axis=0)).astype(int)
    assert img[c[1], c[0]] < 0.3 * top and img[c[1], c[0] + 20] > 0.5 * top
