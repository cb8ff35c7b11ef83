"""Benchmark: calibration accuracy of every image-based method under every imaging condition.

A matrix of cells (method x lens x condition). Each cell renders ``--views`` views of the
method's printed pattern with the independent imaging pipeline (:mod:`labtool.sim.imaging`:
camera responses, PSFs, ink spread, JPEG, decoys, bit depths, occluders ...), calibrates from
the images alone and compares the camera with the truth (:func:`labtool.sim.datasets.
default_camera`, 1280x960 or 640x480, f 1100 px scaled to the width; ``pinhole``: k1 = 0,
``k1``: k1 = -0.15).

Methods (``--methods``, comma list; a family name selects all its variants):

* ``dodecagon``: A4 dodecagon, circumradius 80 mm, ``calibrate_dodecagon_images``;
* ``intersecting`` = ``intersecting-discs``, ``intersecting-outlines`` (two circles r 50 mm,
  centres 60 mm apart, filled or 2 mm rings), ``calibrate_intersecting_images``;
* ``concentric`` = ``concentric-annulus``, ``concentric-outlines`` (r 20 / 60 mm, a black ring or
  two 2 mm rings), ``calibrate_concentric_images``;
* ``opencv`` = ``opencv-chessboard``: a 9x6 chessboard (20 mm squares, A4) at the dodecagon's
  poses, ``cv2.findChessboardCornersSB`` (EXHAUSTIVE|ACCURACY) + ``cv2.calibrateCameraExtended``
  (k1, k2, p1, p2; k3 fixed). The OpenCV peer, not counted in labtool's summary.

Poses: per (lens, seed) the views follow ``render_views``' protocol (tilt 15-60 degrees, the
pattern spanning 25-60 % of the image width, the whole pattern at least 10 px inside the image);
the seed's pose, scene and noise generators are the same for every condition, so a cell differs
from its neighbours only by the condition. The dodecagon and the chessboard share their poses
(drawn for the dodecagon and redrawn until the larger chessboard fits too); each circle pattern
draws its own poses from the same seed, scaled to its size.

Per cell it prints: views used/total; the focal error (max of fx, fy, %); the principal point
error (px); the largest image displacement over a 33x25 pixel grid between the estimated and the
true camera (``disp``: each pixel's true ray projected by the estimated K and distortion) and its
distortion-only part (``dist``: the same with the true K in both models); the worst
``|error| / std`` over fx, fy, cx, cy (``cover``: yes when <= 3); the chosen lens model; the
render and calibration times; and a verdict against the acceptance bounds (1280x960; pixel
bounds scale with the width): dodecagon focal 0.05 %, pp 0.5 px; circles focal 0.1 %, pp 1 px
(the OpenCV peer is judged by the dodecagon's). ``WRONG`` marks a calibration that succeeded
(exit 0) with a camera beyond the bounds or more than 5 reported std off: the dangerous outcome.
Failures are shown as their CLI exit code and message (``exit 3: ...``).

    .venv/bin/python bench/conditions.py                                   # the whole default matrix
    .venv/bin/python bench/conditions.py --methods dodecagon --lens k1 --conditions srgb,blur1.5
    .venv/bin/python bench/conditions.py --methods intersecting,concentric --jobs 2 --json out.json

Results go to stdout, progress to stderr; nothing is cached.
"""

# Single-threaded BLAS for comparable timings (set before numpy loads).
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

# ruff: noqa: E402
import argparse
import json
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
import scipy

from labtool.calib.circles import calibrate_intersecting_images
from labtool.calib.concentric import calibrate_concentric_images
from labtool.calib.dodecagon import calibrate_dodecagon_images
from labtool.calib.refine import RefineOptions
from labtool.errors import LabtoolError
from labtool.models.camera import CameraModel, distort_normalised
from labtool.patterns.chessboard import chessboard_layout
from labtool.patterns.circles import concentric_layout, intersecting_circles_layout
from labtool.patterns.dodecagon import dodecagon_layout
from labtool.sim.datasets import default_camera
from labtool.sim.imaging import CONDITIONS, make_scene, render_view
from labtool.sim.imaging.sensor import OUTPUTS
from labtool.sim.imaging.views import draw_pose, outline_points, pose_fits

CIRCUMRADIUS_MM = 80.0
BOARD = (9, 6)
SQUARE_MM = 20.0
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
TILT_DEG = (15.0, 60.0)
MARGIN_PX = 10.0
LENSES = {"pinhole": 0.0, "k1": -0.15}
FAMILIES = {
    "dodecagon": ("dodecagon",),
    "intersecting": ("intersecting-discs", "intersecting-outlines"),
    "concentric": ("concentric-annulus", "concentric-outlines"),
    "opencv": ("opencv-chessboard",),
}
ALL_METHODS = tuple(m for ms in FAMILIES.values() for m in ms)
DEFAULT_CONDITIONS = (
    "linear,srgb,gamma2.4,scurve,blur1.5,motion5,defocus2,jpeg60,ink+0.15,ink-0.15,decoys,bit12,float,"
    "webcam,occluded"
)
# Acceptance bounds at 1280x960: (focal %, principal point px); px bounds scale with the width.
BOUNDS = {"dodecagon": (0.05, 0.5), "circles": (0.1, 1.0), "opencv": (0.05, 0.5)}
COVER_STD = 3.0  # the reported std "covers" the error when |err| <= 3 std
WRONG_STD = 5.0  # an exit-0 camera more than 5 std off is wrong
GRID = (33, 25)


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def family(method: str) -> str:
    return next(f for f, ms in FAMILIES.items() if method in ms)


def bounds(method: str, width: int) -> tuple[float, float]:
    f = family(method)
    focal, pp = BOUNDS["circles" if f in ("intersecting", "concentric") else f]
    return focal, pp * width / 1280.0


def make_camera(lens: str, size: tuple[int, int]) -> CameraModel:
    return default_camera(k1=LENSES[lens], size=size, f=1100.0 * size[0] / 1280.0)


def make_layout(method: str):
    return {
        "dodecagon": lambda: dodecagon_layout(CIRCUMRADIUS_MM),
        "opencv-chessboard": lambda: chessboard_layout(*BOARD, square_mm=SQUARE_MM),
        "intersecting-discs": lambda: intersecting_circles_layout(style="discs"),
        "intersecting-outlines": lambda: intersecting_circles_layout(style="outlines"),
        "concentric-annulus": lambda: concentric_layout(style="annulus"),
        "concentric-outlines": lambda: concentric_layout(style="outlines"),
    }[method]()


def draw_poses(method: str, camera: CameraModel, n_views: int, rng: np.random.Generator) -> list:
    """The views' poses. The dodecagon and the chessboard share theirs: drawn for the dodecagon
    (``draw_pose``, as ``render_views`` does) and redrawn until the chessboard fits as well."""
    if family(method) in ("dodecagon", "opencv"):
        dod = dodecagon_layout(CIRCUMRADIUS_MM)
        board = outline_points(chessboard_layout(*BOARD, square_mm=SQUARE_MM))
        poses = []
        while len(poses) < n_views:
            R, t = draw_pose(dod, camera, rng, TILT_DEG, margin_px=MARGIN_PX)
            if pose_fits(camera, R, t, board, MARGIN_PX):
                poses.append((R, t))
        return poses
    layout = make_layout(method)
    return [draw_pose(layout, camera, rng, TILT_DEG, margin_px=MARGIN_PX) for _ in range(n_views)]


def render(method: str, lens: str, condition: str, n_views: int, seed: int, size: tuple[int, int]) -> list:
    """``render_views`` with the bench's poses: the seed's pose, scene and noise generators are
    spawned as ``render_views`` does, so every condition sees the same poses."""
    camera = make_camera(lens, size)
    layout = make_layout(method)
    pose_rng, scene_rng, noise_rng = np.random.default_rng(seed).spawn(3)
    poses = draw_poses(method, camera, n_views, pose_rng)
    cond = CONDITIONS[condition]
    scene = make_scene(layout, cond, scene_rng)
    return [
        render_view(layout, camera, R, t, cond, noise_rng, scene=scene, margin_px=MARGIN_PX) for R, t in poses
    ]


@dataclass
class Cell:
    """One calibration: what was asked, what came out, and how it compares with the truth."""

    method: str
    lens: str
    condition: str
    n_views: int
    seed: int
    size: tuple[int, int]
    status: str = "exit 0"  # or "exit 3: message", "error: Type: message"
    n_used: int = 0
    in_image: int = 0
    errors: dict[str, float] = field(default_factory=dict)  # fx, fy, cx, cy (px), signed est - true
    std: dict[str, float] = field(default_factory=dict)
    focal_pct: float = float("nan")
    pp_px: float = float("nan")
    disp_px: float = float("nan")
    dist_px: float = float("nan")
    std_ratio: float = float("nan")  # max |err| / std over fx, fy, cx, cy
    lens_model: str = ""
    rms_px: float = float("nan")
    edges: dict = field(default_factory=dict)
    dropped: list[str] = field(default_factory=list)
    K: list = field(default_factory=list)
    dist: list = field(default_factory=list)
    render_s: float = 0.0
    calib_s: float = 0.0
    verdict: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "exit 0"


def lens_displacements(est: CameraModel, true: CameraModel) -> tuple[float, float]:
    """Largest image displacement (px) over a pixel grid between the two models: each pixel's
    true ray projected by ``est`` (its own K and distortion), and the distortion-only part (the
    true K in both)."""
    w, h = true.image_size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, GRID[0]), np.linspace(0, h - 1, GRID[1]))
    p = np.stack([uu.ravel(), vv.ravel()], axis=-1)
    ray = true.rays(p)[:, :2]
    p_est = est.normalised_to_pixels(distort_normalised(ray, est.dist))
    p_dist = true.normalised_to_pixels(distort_normalised(ray, est.dist))
    return (
        float(np.nanmax(np.linalg.norm(p_est - p, axis=1))),
        float(np.nanmax(np.linalg.norm(p_dist - p, axis=1))),
    )


def compare(cell: Cell, K: np.ndarray, dist: np.ndarray, std: dict, true: CameraModel) -> None:
    Kt = true.K
    est = CameraModel(K, np.r_[np.ravel(dist)[:5], np.zeros(5)][:5], true.image_size)
    e = {
        "fx": K[0, 0] - Kt[0, 0],
        "fy": K[1, 1] - Kt[1, 1],
        "cx": K[0, 2] - Kt[0, 2],
        "cy": K[1, 2] - Kt[1, 2],
    }
    cell.errors = {k: float(v) for k, v in e.items()}
    cell.std = {k: float(v) for k, v in std.items()}
    cell.focal_pct = 100 * max(abs(e["fx"]) / Kt[0, 0], abs(e["fy"]) / Kt[1, 1])
    cell.pp_px = float(np.hypot(e["cx"], e["cy"]))
    cell.disp_px, cell.dist_px = lens_displacements(est, true)
    ratios = [abs(e[k]) / std[k] if std.get(k, 0) > 0 else np.inf for k in e]
    cell.std_ratio = float(max(ratios))
    cell.K, cell.dist = est.K.tolist(), est.dist.tolist()


def to_uint8(image: np.ndarray, output: str) -> np.ndarray:
    """What an OpenCV user does with a 12-bit, 16-bit or float frame: scale it to 8 bits by the
    format's full scale."""
    if image.dtype == np.uint8:
        return image
    return np.clip(np.rint(image.astype(np.float64) * (255.0 / OUTPUTS[output])), 0, 255).astype(np.uint8)


def calibrate_opencv(cell: Cell, frames: list, condition: str) -> None:
    obj = np.c_[
        chessboard_layout(*BOARD, square_mm=SQUARE_MM).features["corners"], np.zeros(BOARD[0] * BOARD[1])
    ]
    obj = obj.astype(np.float32)
    pts = []
    for i, f in enumerate(frames):
        found, c = cv2.findChessboardCornersSB(
            to_uint8(f.image, CONDITIONS[condition].sensor.output), BOARD, flags=SB_FLAGS
        )
        if found:
            pts.append(c.astype(np.float32))
        else:
            cell.dropped.append(f"view{i:02d}: findChessboardCornersSB found no board")
    cell.n_used = len(pts)
    if len(pts) < 3:
        cell.status = f"exit 3: the chessboard was found in {len(pts)} of {len(frames)} views (need 3)"
        return
    true = frames[0].camera
    try:
        rms, K, dist, _, _, std_in, _, _ = cv2.calibrateCameraExtended(
            [obj] * len(pts), pts, true.image_size, None, None, flags=cv2.CALIB_FIX_K3
        )
    except cv2.error as e:
        cell.status = "error: cv2.error: " + str(e).strip().splitlines()[-1]
        return
    s = np.ravel(std_in)
    compare(
        cell,
        K,
        np.ravel(dist),
        dict(zip(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"), s, strict=False)),
        true,
    )
    cell.lens_model = "k1k2p1p2"
    cell.rms_px = float(rms)


def calibrate_labtool(cell: Cell, frames: list, ink_offset: bool) -> None:
    images = [f.image for f in frames]
    names = [f"view{i:02d}" for i in range(len(frames))]
    opts = RefineOptions()
    fam = family(cell.method)
    if fam == "dodecagon":
        res = calibrate_dodecagon_images(images, names, circumradius_mm=CIRCUMRADIUS_MM, options=opts)
    else:
        opts = RefineOptions(ink_offset=None if ink_offset else False)
        layout = make_layout(cell.method)
        fn = calibrate_intersecting_images if fam == "intersecting" else calibrate_concentric_images
        res = fn(images, names, layout, options=opts)
    cell.n_used = sum(v.used for v in res.views)
    cell.dropped = [f"{v.name}: {v.reason}" for v in res.views if not v.used]
    compare(cell, res.camera.K, res.camera.dist, res.std, frames[0].camera)
    lm = getattr(res, "lens_model", None)
    cell.lens_model = str(lm.get("model", "-")) if isinstance(lm, dict) else "-"  # None: not reported
    cell.edges = dict(getattr(res, "edges", None) or {})
    cell.rms_px = float(res.rms_px)


def judge(cell: Cell) -> None:
    if not cell.ok:
        cell.verdict = cell.status.split(":")[0]
        return
    focal, pp = bounds(cell.method, cell.size[0])
    beyond = []
    if not cell.focal_pct <= focal:
        beyond.append("focal")
    if not cell.pp_px <= pp:
        beyond.append("pp")
    if not cell.std_ratio <= WRONG_STD:
        beyond.append(f">{WRONG_STD:g}std")
    cell.verdict = "WRONG " + ",".join(beyond) if beyond else "ok"


def run_cell(spec: tuple) -> Cell:
    """Render and calibrate one cell (runs in a worker process with ``--jobs``)."""
    method, lens, condition, n_views, seed, size, ink_offset = spec
    cv2.setNumThreads(1)
    cell = Cell(method, lens, condition, n_views, seed, size)
    t0 = time.perf_counter()
    frames = render(method, lens, condition, n_views, seed, size)
    cell.render_s = time.perf_counter() - t0
    cell.in_image = sum(f.in_image for f in frames)
    t0 = time.perf_counter()
    try:
        if method == "opencv-chessboard":
            calibrate_opencv(cell, frames, condition)
        else:
            calibrate_labtool(cell, frames, ink_offset)
    except LabtoolError as e:
        cell.status = f"exit {e.exit_code}: {e}"
    except Exception as e:  # a bug, shown and counted, never hidden
        cell.status = f"error: {type(e).__name__}: {e}"
    cell.calib_s = time.perf_counter() - t0
    judge(cell)
    return cell


def fmt(x: float, spec: str, width: int) -> str:
    return f"{x:{width}{spec}}" if np.isfinite(x) else f"{'-':>{width}}"


HEADER = (
    f"{'method':<21} {'lens':<7} {'condition':<9} {'used':>5} {'focal%':>7} {'pp px':>6} {'disp':>6} "
    f"{'dist':>6} {'cover':>9} {'model':<8} {'render':>6} {'calib':>6}  verdict"
)


def row(c: Cell) -> str:
    used = f"{c.n_used}/{c.n_views}"
    if c.ok:
        cover = ("yes" if c.std_ratio <= COVER_STD else "NO") + f" {fmt(c.std_ratio, '.1f', 5)}"
        vals = (
            f"{fmt(c.focal_pct, '.3f', 7)} {fmt(c.pp_px, '.2f', 6)} {fmt(c.disp_px, '.2f', 6)} "
            f"{fmt(c.dist_px, '.2f', 6)} {cover:>9} {c.lens_model:<8}"
        )
    else:
        vals = f"{'':<7} {'':<6} {'':<6} {'':<6} {'':<9} {'':<8}"
    line = (
        f"{c.method:<21} {c.lens:<7} {c.condition:<9} {used:>5} {vals} {c.render_s:6.1f} {c.calib_s:6.1f}"
        f"  {c.verdict if c.ok else c.status}"
    )
    if c.ok and c.verdict != "ok":
        line += "   <<<<<<<<"
    return line


def summary(cells: list[Cell]) -> None:
    print()
    for label, group in (
        ("labtool", [c for c in cells if family(c.method) != "opencv"]),
        ("OpenCV peer", [c for c in cells if family(c.method) == "opencv"]),
    ):
        if not group:
            continue
        n_ok = sum(c.verdict == "ok" for c in group)
        n3 = sum(c.status.startswith("exit 3") for c in group)
        other = [c for c in group if not c.ok and not c.status.startswith("exit 3")]
        wrong = [c for c in group if c.ok and c.verdict != "ok"]
        all_views = sum(c.ok and c.n_used == c.n_views for c in group)
        print(f"## Summary, {label}: {len(group)} cells")
        print(f"  meet the acceptance bounds (and within {WRONG_STD:g} std): {n_ok}")
        print(f"  exit 3 (calibration refused): {n3}")
        if other:
            print(f"  other failures: {len(other)}")
            for c in other:
                print(f"    {c.method} {c.lens} {c.condition}: {c.status}")
        print(f"  exit 0 using every view: {all_views}")
        mark = "!!!!" if wrong else ""
        print(
            f"  {mark} exit 0 with a WRONG camera (beyond the bounds or > {WRONG_STD:g} std): "
            f"{len(wrong)} {mark}"
        )
        for c in wrong:
            e = c.errors
            ratios = " ".join(
                f"{k} {e[k]:+.2f}px/{c.std.get(k, float('nan')):.2f}" for k in ("fx", "fy", "cx", "cy")
            )
            print(
                f"    !! {c.method} {c.lens} {c.condition}: {c.verdict[6:]}; focal {c.focal_pct:.3f} %, "
                f"pp {c.pp_px:.2f} px; err/std {ratios}"
            )
        for c in group:
            for d in c.dropped:
                print(f"  view left out: {c.method} {c.lens} {c.condition}: {d}")


def expand_methods(text: str) -> list[str]:
    out: list[str] = []
    for name in (s.strip() for s in text.split(",") if s.strip()):
        if name in FAMILIES:
            out.extend(FAMILIES[name])
        elif name in ALL_METHODS:
            out.append(name)
        else:
            raise SystemExit(
                f"unknown method {name!r}; use {', '.join(dict.fromkeys([*FAMILIES, *ALL_METHODS]))}"
            )
    return list(dict.fromkeys(out))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--methods",
        default="dodecagon,intersecting,concentric,opencv",
        help=f"comma list of {', '.join(FAMILIES)} or variants {', '.join(ALL_METHODS)}",
    )
    ap.add_argument("--conditions", default=DEFAULT_CONDITIONS, help="comma list of presets (or 'all')")
    ap.add_argument("--lens", default="pinhole,k1", help="comma list of pinhole, k1 (k1 = -0.15)")
    ap.add_argument("--views", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", default="1280x960", choices=("1280x960", "640x480"))
    ap.add_argument("--jobs", type=int, default=1, help="cells rendered and calibrated in parallel")
    ap.add_argument(
        "--no-ink-offset",
        dest="ink_offset",
        action="store_false",
        help="circle methods hold the printed radii (no ink-spread estimate; the default estimates it)",
    )
    ap.add_argument("--json", metavar="OUT", help="write every cell as JSON")
    args = ap.parse_args(argv)

    methods = expand_methods(args.methods)
    conds = list(CONDITIONS) if args.conditions == "all" else [s.strip() for s in args.conditions.split(",")]
    unknown = [c for c in conds if c not in CONDITIONS]
    if unknown:
        raise SystemExit(f"unknown conditions {', '.join(unknown)}; presets: {', '.join(CONDITIONS)}")
    lenses = [s.strip() for s in args.lens.split(",")]
    if any(x not in LENSES for x in lenses):
        raise SystemExit(f"unknown lens in {args.lens!r}; use pinhole, k1")
    size = tuple(int(v) for v in args.size.split("x"))

    cam = make_camera(lenses[0], size)
    print("# Calibration under imaging conditions (labtool.sim.imaging)")
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, opencv {cv2.__version__}; BLAS and OpenCV "
        f"single-threaded, {args.jobs} job(s)"
    )
    print(
        f"camera: {size[0]}x{size[1]}, fx {cam.fx:.1f} fy {cam.fy:.1f} "
        f"cx {cam.K[0, 2]:.1f} cy {cam.K[1, 2]:.1f}; "
        f"lenses: {', '.join(f'{x} (k1 {LENSES[x]:g})' for x in lenses)}"
    )
    print(
        f"views: {args.views} per cell, seed {args.seed}, tilt {TILT_DEG[0]:g}-{TILT_DEG[1]:g} deg; "
        f"circle ink offset {'estimated (default)' if args.ink_offset else 'not estimated'}"
    )
    fb = {f: bounds(FAMILIES[f][0], size[0]) for f in ("dodecagon", "intersecting")}
    print(
        f"bounds: dodecagon focal {fb['dodecagon'][0]:g} %, pp {fb['dodecagon'][1]:g} px; circles focal "
        f"{fb['intersecting'][0]:g} %, pp {fb['intersecting'][1]:g} px; opencv judged as dodecagon"
    )
    print(
        "columns: focal% = max |f - f_true| / f_true; pp = principal point error; "
        "disp = largest displacement (px) of a true ray through the estimated camera;"
    )
    print(
        f"  dist = the same with the true K (distortion only); cover = max |err|/std over fx fy cx cy "
        f"(yes <= {COVER_STD:g}); render/calib in s"
    )
    sys.stdout.flush()

    specs = [
        (m, lens, c, args.views, args.seed, size, args.ink_offset)
        for m in methods
        for lens in lenses
        for c in conds
    ]
    t_start = time.perf_counter()
    cells: list[Cell] = []
    print()
    print(HEADER)

    def done(c: Cell) -> None:
        cells.append(c)
        print(row(c), flush=True)
        log(
            f"[{len(cells)}/{len(specs)}] {c.method} {c.lens} {c.condition}: {c.verdict} "
            f"({c.render_s + c.calib_s:.1f} s, {time.perf_counter() - t_start:.0f} s elapsed)"
        )

    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for c in pool.map(run_cell, specs):
                done(c)
    else:
        for s in specs:
            done(run_cell(s))

    summary(cells)
    total = time.perf_counter() - t_start
    print(f"\ntotal {total:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {"args": vars(args), "seconds": total, "cells": [asdict(c) for c in cells]}, fh, indent=1
            )
        log(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
