"""Degenerate view sets are refused with advice, good ones are not (labtool.calib.degeneracy).

Feature-level synthetic data: the exact dodecagon vertices (circumradius 80 mm) or circle edge
points, projected with a 1280x960 camera of f = 1100 px, plus 0.05-0.2 px Gaussian noise.
Degenerate kinds: all planes parallel (one orientation, random in-plane rotation and position);
all tilts about one axis (a random axis in the image plane, tilts +-15-60 deg); fewer views than
the model needs. Good sets: 12 views from the spec's pose protocol (tilt 15-60 deg, random axes).
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from labtool import geometry as g
from labtool.calib import degeneracy as dg
from labtool.calib.circles import CircleView, calibrate_intersecting_circles, intersecting_target
from labtool.calib.concentric import calibrate_concentric, concentric_target
from labtool.calib.polygon import calibrate_polygon
from labtool.calib.views import PolygonView
from labtool.errors import DegenerateInputError
from labtool.patterns.dodecagon import regular_polygon_vertices
from labtool.sim.protocols import spec_protocol_pose

SIZE = (1280, 960)
K = np.array([[1100.0, 0.0, 639.5], [0.0, 1100.0, 479.5], [0.0, 0.0, 1.0]])
RADIUS = 80.0
FRONT = np.diag([1.0, -1.0, -1.0])  # the target facing the camera, fronto-parallel
KINDS = ("parallel", "one_axis", "too_few")


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _project(R, t, XY):
    return g.apply_homography(K @ np.c_[R[:, 0], R[:, 1], t], XY)


def _place(rng, R):
    """A translation putting the target (front side to the camera) wholly inside the image."""
    rim = regular_polygon_vertices(RADIUS * 1.3, 24)
    while True:
        u, v = rng.uniform(0.25, 0.75) * SIZE[0], rng.uniform(0.25, 0.75) * SIZE[1]
        t = rng.uniform(500, 800) * np.linalg.solve(K, [u, v, 1.0])
        uv = _project(R, t, rim)
        if R[:, 2] @ t < 0 and np.all((uv > 5) & (uv < np.array(SIZE) - 6)):
            return t


def _good_poses(rng, n):
    out = []
    while len(out) < n:
        R, _ = spec_protocol_pose(rng, (15.0, 60.0))  # the target's +Z faces the camera
        out.append((R, _place(rng, R)))
    return out


def _parallel_poses(rng, n):
    R0, _ = spec_protocol_pose(rng, (15.0, 60.0))
    out = []
    for _ in range(n):
        R = R0 @ _Rz(rng.uniform(0, 2 * np.pi))
        out.append((R, _place(rng, R)))
    return out


def _one_axis_poses(rng, n):
    a = rng.uniform(0, np.pi)
    d = np.array([np.cos(a), np.sin(a), 0.0])
    out = []
    for _ in range(n):
        th = np.radians(rng.uniform(15, 60)) * rng.choice([-1, 1])
        R = g.rotation_about(d, th) @ FRONT @ _Rz(rng.uniform(0, 2 * np.pi))
        out.append((R, _place(rng, R)))
    return out


def _poses(kind, rng, n=12):
    if kind == "good":
        return _good_poses(rng, n)
    if kind == "parallel":
        return _parallel_poses(rng, n)
    if kind == "one_axis":
        return _one_axis_poses(rng, n)
    return _good_poses(rng, 1)  # too_few: one view, the zero-skew model needs 2


def _polygon_views(rng, poses, sigma):
    out = []
    for i, (R, t) in enumerate(poses):
        uv = _project(R, t, regular_polygon_vertices(RADIUS, 12, rng.uniform(0, 2 * np.pi)))
        out.append(PolygonView(f"v{i}", uv + sigma * rng.standard_normal(uv.shape)))
    return out


def _circle_views(rng, poses, sigma, circles, n_points=60):
    out = []
    for i, (R, t) in enumerate(poses):
        pts = []
        for (cx, cy), r in circles:
            a = rng.uniform(0, 2 * np.pi, n_points)
            uv = _project(R, t, np.c_[cx + r * np.cos(a), cy + r * np.sin(a)])
            pts.append(uv + sigma * rng.standard_normal(uv.shape))
        out.append(CircleView(f"v{i}", pts))
    return out


def _refused(fn) -> DegenerateInputError | None:
    try:
        fn()
    except DegenerateInputError as err:
        return err
    return None


# -- the dodecagon: 200 trials per degenerate kind, linear + full calibration path ----------------


@pytest.mark.parametrize("kind", KINDS)
def test_dodecagon_degenerate_sets_refused(kind):
    refused, returned = 0, []
    for seed in range(200):
        rng = np.random.default_rng([seed, KINDS.index(kind)])
        sigma = rng.uniform(0.05, 0.2)
        views = _polygon_views(rng, _poses(kind, rng), sigma)
        try:
            res = calibrate_polygon(views, SIZE, circumradius_mm=RADIUS)
            returned.append(res.camera.K[0, 0])
        except DegenerateInputError as err:
            assert err.advice, err
            refused += 1
    assert refused == 200, f"{kind}: {len(returned)} returned a K, fx {returned}"


def test_dodecagon_good_sets_ok():
    """No false alarms: 100 good 12-view sets are all "ok" and give K within 2 %."""
    stats = []
    for seed in range(100):
        rng = np.random.default_rng([seed, 9])
        views = _polygon_views(rng, _poses("good", rng), rng.uniform(0.05, 0.2))
        res = calibrate_polygon(views, SIZE, circumradius_mm=RADIUS, refine=seed < 5)
        det = res.determinacy
        assert det["status"] == "ok", (seed, det["warnings"])
        assert res.warnings == []
        assert abs(res.camera.K[0, 0] / 1100 - 1) < 0.02
        stats.append((det["gap"], det["sv_ratio"], det["diversity"]["common_axis_rel"]))
    s = np.array(stats)
    assert s[:, 0].min() > 10 * dg.GAP_UNDETERMINED  # measured min ~0.28
    assert s[:, 2].min() > 4 * dg.ONE_AXIS_REL  # measured min ~0.3


def test_refusal_names_the_configuration():
    rng = np.random.default_rng(3)
    err = _refused(lambda: calibrate_polygon(_polygon_views(rng, _poses("parallel", rng), 0.1), SIZE))
    assert "parallel" in err.message and "tilt" in err.advice
    err = _refused(lambda: calibrate_polygon(_polygon_views(rng, _poses("one_axis", rng), 0.1), SIZE))
    assert "same axis" in err.message and "second axis" in err.advice
    err = _refused(lambda: calibrate_polygon(_polygon_views(rng, _poses("too_few", rng), 0.1), SIZE))
    assert "need at least 2" in err.message and err.advice


# -- circles: 50 trials per kind -------------------------------------------------------------------


CIRCLE_METHODS = {
    "intersecting": (calibrate_intersecting_circles, intersecting_target()),
    "concentric": (calibrate_concentric, concentric_target()),
}


@pytest.mark.parametrize("method", CIRCLE_METHODS)
@pytest.mark.parametrize("kind", KINDS)
def test_circle_degenerate_sets_refused(method, kind):
    calibrate, circles = CIRCLE_METHODS[method]
    for seed in range(50):
        rng = np.random.default_rng([seed, KINDS.index(kind), 5])
        views = _circle_views(rng, _poses(kind, rng), rng.uniform(0.05, 0.2), circles)
        err = _refused(lambda v=views: calibrate(v, SIZE, circles=circles, refine=False))
        assert err is not None and err.advice, (method, kind, seed)


@pytest.mark.parametrize("method", CIRCLE_METHODS)
def test_circle_good_sets_ok(method):
    calibrate, circles = CIRCLE_METHODS[method]
    for seed in range(30):
        rng = np.random.default_rng([seed, 21])
        views = _circle_views(rng, _poses("good", rng), rng.uniform(0.05, 0.2), circles)
        res = calibrate(views, SIZE, circles=circles, refine=False)
        assert res.determinacy["status"] == "ok", (seed, res.warnings)
        assert abs(res.camera.K[0, 0] / 1100 - 1) < 0.03


# -- the measures themselves --------------------------------------------------------------------------


def test_pose_diversity_noise_free():
    rng = np.random.default_rng(1)
    lines = lambda poses: [np.linalg.inv(K @ np.c_[R[:, 0], R[:, 1], t]).T @ [0, 0, 1.0] for R, t in poses]  # noqa: E731
    par = dg.pose_diversity(lines(_parallel_poses(rng, 6)), SIZE, K)
    assert par.normal_spread_deg < 1e-6 and par.tilt_range_deg < 1e-6
    one = dg.pose_diversity(lines(_one_axis_poses(rng, 6)), SIZE, K)
    assert one.common_axis_rel < 1e-6 and one.axis_resultant > 1 - 1e-9
    poses = _good_poses(rng, 12)
    good = dg.pose_diversity(lines(poses), SIZE, K)
    tilt = [np.degrees(np.arccos(abs(R[2, 2]))) for R, _ in poses]
    assert np.allclose(good.tilt_deg, tilt, atol=1e-6)
    assert good.normal_spread_deg > 10 and good.common_axis_rel > 0.2 and good.axis_resultant < 0.8
    # the parallel / one-axis tests do not depend on K: a wrong K keeps them at zero
    Kw = np.array([[700.0, 0, 500], [0, 900.0, 400], [0, 0, 1]])
    assert dg.pose_diversity(lines(_parallel_poses(rng, 5)), SIZE, Kw).normal_spread_deg < 1e-6
    assert dg.pose_diversity(lines(_one_axis_poses(rng, 5)), SIZE, Kw).common_axis_rel < 1e-6


def test_coverage_and_implausible_K():
    assert dg.image_coverage([np.array([[0.0, 0.0], [1279.0, 959.0]])], SIZE) == pytest.approx(2 / 48)
    assert dg.implausible_K(K, SIZE) == ""
    assert "focal" in dg.implausible_K(np.diag([30.0, 30.0, 1.0]), SIZE)
    far = np.array([[1100.0, 0, 9000], [0, 1100, 480], [0, 0, 1]])
    assert "principal point" in dg.implausible_K(far, SIZE)
    assert "aspect" in dg.implausible_K(np.array([[1100.0, 0, 640], [0, 200, 480], [0, 0, 1]]), SIZE)


def test_weak_set_warns():
    """Two views 6-10 degrees apart: K is given, with a warning that it is weakly determined."""
    found = 0
    for seed in range(200):
        rng = np.random.default_rng([seed, 31])
        R0 = _good_poses(rng, 1)[0][0]
        R1 = g.rotation_about(np.r_[rng.normal(size=2), 0.0], np.radians(rng.uniform(6, 10))) @ R0
        views = _polygon_views(rng, [(R0, _place(rng, R0)), (R1, _place(rng, R1))], 0.05)
        try:
            res = calibrate_polygon(views, SIZE, refine=False)
        except DegenerateInputError:
            continue
        if res.determinacy["status"] == "weak":
            assert res.warnings and "weakly determined" in res.warnings[0]
            found += 1
    assert found > 0


# -- the CLI: rendered parallel views exit 3 with advice ---------------------------------------------


def test_cli_parallel_views_exit_3(tmp_path):
    from labtool.cli import app
    from labtool.imageio import write_image_atomic
    from labtool.patterns.dodecagon import dodecagon_layout
    from labtool.sim.datasets import default_camera
    from labtool.sim.render import RenderSettings, render_exposures
    from labtool.sim.views import target_scene

    cam = default_camera(k1=0.0, size=(640, 480), f=550.0)
    layout = dodecagon_layout(80.0)
    rng = np.random.default_rng(4)
    R0 = g.rotation_about(np.array([1.0, 0.3, 0.0]), np.radians(35)) @ FRONT
    for i, (u, v) in enumerate([(250, 220), (390, 260), (320, 200)]):
        R = R0 @ _Rz(0.7 * i)
        t = 900.0 * np.linalg.solve(cam.K, [u, v, 1.0])
        scene = target_scene(layout, R, t)
        (frame,) = render_exposures(scene, cam, np.eye(3), np.zeros(3), [RenderSettings(noise_grey=1.0)], rng)
        write_image_atomic(tmp_path / f"view_{i}.png", frame.image)
    r = CliRunner().invoke(app, ["calibrate", "dodecagon", str(tmp_path), "-q"])
    assert r.exit_code == 3, r.output + r.stderr
    line = r.stderr.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in r.output + r.stderr
    assert "parallel" in line and " - " in line  # the reason, then the advice
