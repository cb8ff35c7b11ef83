"""Benchmark: labtool's dodecagon calibration against OpenCV's chessboard calibration.

Both targets are rendered by the simulated lab at the *same* random poses with the *same* render
settings, clutter and noise seeds: per trial the poses are drawn once, keeping the dodecagon's
vertices and the chessboard's outline inside the image, and each pose is rendered once per
pattern and exposed at every noise level. Both methods estimate the same model: fx, fy, cx, cy,
k1, k2, p1, p2 with zero skew and k3 = 0 (labtool: ``calibrate_dodecagon_images`` with default
``RefineOptions``; OpenCV: ``calibrateCamera`` with ``CALIB_FIX_K3`` on the corners of
``findChessboardCornersSB``; also shown: the same corners refined by ``cornerSubPix``).

    /work/venv/bin/python bench/dodecagon_vs_opencv.py [--quick] [--trials N] [--seed S]

Prints the machine, a table of intrinsic errors against the ground truth for 5, 10 and 20 views
at two noise levels (``--quick``: 2 trials, 5 and 10 views), the detectors' point accuracy, all
failures with their reasons, and the detection time per 1280x960 frame. Progress goes to stderr.
Nothing is cached between runs.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import cv2
import numpy as np
import scipy

from labtool.calib.dodecagon import calibrate_dodecagon_images
from labtool.calib.refine import RefineOptions
from labtool.detect.polygon import detect_polygon
from labtool.models.camera import CameraModel
from labtool.patterns.chessboard import chessboard_layout
from labtool.patterns.dodecagon import dodecagon_layout
from labtool.sim.datasets import default_camera
from labtool.sim.render import RenderSettings, render_exposures
from labtool.sim.views import ViewSampling, random_target_pose, target_scene

CIRCUMRADIUS_MM = 80.0
BOARD = (9, 6)  # inner corners (cols, rows), OpenCV's patternSize
SQUARE_MM = 20.0  # 25 mm squares plus a one-square quiet zone do not fit on A4
NOISES = (1.0, 4.0)
BLUR_PX = 0.7
SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
SB_FLAGS_NAME = "EXHAUSTIVE|ACCURACY"
SUBPIX_WIN = 5  # cornerSubPix half window (px): an 11x11 window
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
CV_CALIB_FLAGS = cv2.CALIB_FIX_K3
PATTERNS = ("dodecagon", "chessboard")
METHODS = ("labtool", "opencv", "opencv_subpix")
LABELS = {
    "labtool": "labtool dodecagon",
    "opencv": "OpenCV chessboard (SB)",
    "opencv_subpix": "OpenCV chessboard (SB + cornerSubPix)",
}
TIMING_FRAMES = 20
GROSS_PX = 2.0  # a detected point this far from the truth is a gross error


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Outcome:
    """One calibration of one method on one view set."""

    ok: bool
    errors: tuple[float, float, float, float] = (np.nan, np.nan, np.nan, np.nan)  # fx %, fy %, pp px, k1
    seconds: float = 0.0
    n_used: int = 0
    message: str = ""


@dataclass
class Tally:
    """Everything collected for one (views, noise) cell and one method."""

    outcomes: list[Outcome] = field(default_factory=list)
    det_fail: int = 0
    det_total: int = 0
    dropped: list[str] = field(default_factory=list)  # reasons: detected, rejected by the calibration


def intrinsic_errors(K: np.ndarray, dist: np.ndarray, true: CameraModel) -> tuple:
    Kt, dt = true.K, true.dist
    return (
        100 * abs(K[0, 0] - Kt[0, 0]) / Kt[0, 0],
        100 * abs(K[1, 1] - Kt[1, 1]) / Kt[1, 1],
        float(np.hypot(K[0, 2] - Kt[0, 2], K[1, 2] - Kt[1, 2])),
        abs(float(np.ravel(dist)[0]) - dt[0]),
    )


def nearest_distances(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distance (px) of each found point to its nearest true point (order-free)."""
    return np.linalg.norm(found[:, None, :] - truth[None, :, :], axis=2).min(axis=1)


def render_trial(seed: int, n_views: int, camera: CameraModel, layouts: dict, settings: list) -> dict:
    """Per pattern and noise level, the frames of ``n_views`` shared random poses."""
    rng = np.random.default_rng([seed, 0])
    must_see = np.vstack(
        [layouts["dodecagon"].features["vertices"], layouts["chessboard"].features["outline"]]
    )
    radius = float(np.max(np.linalg.norm(must_see, axis=1)))
    frames: dict = {p: [[] for _ in settings] for p in PATTERNS}
    for i in range(n_views):
        R, t = random_target_pose(rng, camera, must_see, radius, ViewSampling())
        for p in PATTERNS:
            t0 = time.perf_counter()
            # The same clutter and the same noise draws for both patterns; clutter seeds are the
            # view index (bounded memory: the sim caches each clutter texture).
            scene = target_scene(layouts[p], R, t, clutter_seed=i)
            exposed = render_exposures(
                scene, camera, np.eye(3), np.zeros(3), settings, np.random.default_rng([seed, 1, i])
            )
            for j, f in enumerate(exposed):
                frames[p][j].append(f)
            log(f"  rendered view {i + 1}/{n_views} {p:10s} ({time.perf_counter() - t0:.1f} s)")
    return frames


def calibrate_labtool(frames: list, det_ok: list[bool], tally: Tally) -> Outcome:
    names = [f"view{i:02d}" for i in range(len(frames))]
    t0 = time.perf_counter()
    try:
        res = calibrate_dodecagon_images(
            [f.image for f in frames], names, circumradius_mm=CIRCUMRADIUS_MM, options=RefineOptions()
        )
    except Exception as e:  # counted and reported, never hidden
        return Outcome(False, seconds=time.perf_counter() - t0, message=f"{type(e).__name__}: {e}")
    dt = time.perf_counter() - t0
    for v, detected in zip(res.views, det_ok, strict=True):
        if detected and not v.used:  # detected, then rejected by the calibration's view audit
            tally.dropped.append(v.reason)
    errors = intrinsic_errors(res.camera.K, res.camera.dist, frames[0].truth.camera)
    return Outcome(True, errors, dt, sum(v.used for v in res.views))


def calibrate_opencv(corners: list, camera: CameraModel, obj: np.ndarray) -> Outcome:
    pts = [c for c in corners if c is not None]
    if not pts:
        return Outcome(False, message="no view with the chessboard found")
    t0 = time.perf_counter()
    try:
        _, K, dist, _, _ = cv2.calibrateCamera(
            [obj] * len(pts), pts, camera.image_size, None, None, flags=CV_CALIB_FLAGS
        )
    except cv2.error as e:
        return Outcome(False, seconds=time.perf_counter() - t0, message=f"cv2.error: {e}".splitlines()[0])
    return Outcome(True, intrinsic_errors(K, dist, camera), time.perf_counter() - t0, len(pts))


def fmt(x: float, w: int = 7, p: int = 3) -> str:
    return f"{x:{w}.{p}f}" if np.isfinite(x) else f"{'-':>{w}s}"


def print_table(other: str, view_counts, tallies: dict) -> None:
    """Errors of labtool and of ``other`` side by side, with the ratio other/labtool."""
    hdr_m = f"{'fx%':>7s}{'fy%':>7s}{'pp px':>7s}{'|dk1|':>8s}  {'fail':>11s}"
    print(f"{'':12s}| {LABELS['labtool']:^42s}| {LABELS[other]:^42s}| {'ratio OpenCV/labtool':^23s}")
    print(f"{'views':>5s}{'noise':>6s} | {hdr_m}  | {hdr_m}  | {'fx':>5s}{'fy':>6s}{'pp':>6s}{'k1':>6s}")
    for n in view_counts:
        for nz in NOISES:
            cells, means = [], {}
            for m in ("labtool", other):
                ta = tallies[n, nz, m]
                ok = [o.errors for o in ta.outcomes if o.ok]
                means[m] = np.mean(ok, axis=0) if ok else np.full(4, np.nan)
                n_raise = sum(not o.ok for o in ta.outcomes)
                fail = f"{ta.det_fail}/{ta.det_total} {n_raise}/{len(ta.outcomes)}"
                mu = means[m]
                errs = f"{fmt(mu[0], 7, 3)}{fmt(mu[1], 7, 3)}{fmt(mu[2], 7, 2)}{fmt(mu[3], 8, 4)}"
                cells.append(f"{errs}  {fail:>11s}")
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = means[other] / means["labtool"]
            rs = "".join(fmt(r, 6 if k else 5, 2) for k, r in enumerate(ratio))
            print(f"{n:5d}{nz:6.1f} | {cells[0]}  | {cells[1]}  | {rs}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 trials, 5 and 10 views only")
    ap.add_argument("--trials", type=int, default=None, help="number of trials (default 5, quick 2)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first trial")
    args = ap.parse_args(argv)
    n_trials = args.trials or (2 if args.quick else 5)
    view_counts = (5, 10) if args.quick else (5, 10, 20)
    n_poses = max(view_counts)
    t_start = time.perf_counter()

    camera = default_camera()
    layouts = {
        "dodecagon": dodecagon_layout(CIRCUMRADIUS_MM),
        "chessboard": chessboard_layout(*BOARD, square_mm=SQUARE_MM),
    }
    obj = np.c_[layouts["chessboard"].features["corners"], np.zeros(BOARD[0] * BOARD[1])].astype(np.float32)
    settings = [RenderSettings(blur_px=BLUR_PX, noise_grey=n) for n in NOISES]
    K, d = camera.K, camera.dist

    print("labtool dodecagon vs OpenCV chessboard: calibration on the same simulated poses")
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}, "
        f"numpy {np.__version__}, scipy {scipy.__version__}, opencv {cv2.__version__}"
    )
    print(
        f"camera: {camera.image_size[0]}x{camera.image_size[1]}, fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} "
        f"cx {K[0, 2]:.1f} cy {K[1, 2]:.1f}, dist {np.round(d, 4).tolist()}"
    )
    cb = layouts["chessboard"].page_size_mm
    print(
        f"targets: dodecagon circumradius {CIRCUMRADIUS_MM:g} mm (A4) | chessboard {BOARD[0]}x{BOARD[1]} "
        f"inner corners, {SQUARE_MM:g} mm squares ({cb[0]:g}x{cb[1]:g} mm sheet)"
    )
    vs = ViewSampling()
    print(
        f"views: tilt {vs.tilt_deg[0]:g}-{vs.tilt_deg[1]:g} deg, cluttered backdrop, supersample "
        f"{settings[0].supersample}, blur {BLUR_PX} px, noise {' and '.join(f'{n:g}' for n in NOISES)} grey"
    )
    print("model (both): fx, fy, cx, cy, k1, k2, p1, p2; skew 0, k3 0")
    print(
        f"opencv: findChessboardCornersSB(flags={SB_FLAGS_NAME}) [+ cornerSubPix "
        f"{2 * SUBPIX_WIN + 1}x{2 * SUBPIX_WIN + 1}], calibrateCamera(flags=CALIB_FIX_K3)"
    )
    print(
        f"trials: {n_trials} (seeds {args.seed}..{args.seed + n_trials - 1}), {n_poses} poses each; "
        f"the {'/'.join(map(str, view_counts))}-view sets are the first n poses of a trial"
    )
    sys.stdout.flush()

    tallies = {(n, nz, m): Tally() for n in view_counts for nz in NOISES for m in METHODS}
    reasons: dict[str, Counter] = {p: Counter() for p in PATTERNS}
    calib_errors: dict[str, Counter] = {m: Counter() for m in METHODS}
    point_err: dict = {(nz, m): [] for nz in NOISES for m in METHODS}
    gross: dict = {m: [] for m in METHODS}  # per view with gross errors: (noise, n points, worst px)
    order_mismatch = 0
    timing_frames: dict = {p: [] for p in PATTERNS}

    def record_points(nz: float, m: str, found: np.ndarray, truth: np.ndarray) -> None:
        dist = nearest_distances(found, truth)
        point_err[nz, m].append(float(np.sqrt(np.mean(dist**2))))
        if np.any(dist > GROSS_PX):
            gross[m].append((nz, int(np.sum(dist > GROSS_PX)), float(dist.max())))

    for trial in range(n_trials):
        seed = args.seed + trial
        log(f"trial {trial + 1}/{n_trials} (seed {seed}): rendering {n_poses} poses x 2 patterns")
        frames = render_trial(seed, n_poses, camera, layouts, settings)
        for p in PATTERNS:
            room = TIMING_FRAMES - len(timing_frames[p])
            timing_frames[p].extend(f.image for f in frames[p][0][:room])
        for j, nz in enumerate(NOISES):
            # Detection once per frame, for the failure reasons and the point accuracy.
            dets = []
            for f in frames["dodecagon"][j]:
                det = detect_polygon(f.image)
                dets.append(det.ok)
                if det.ok:
                    truth = f.truth.features["target/vertices"]
                    record_points(nz, "labtool", det.vertices, truth)
                else:
                    reasons["dodecagon"][det.reason] += 1
            corners: dict[str, list] = {"opencv": [], "opencv_subpix": []}
            for f in frames["chessboard"][j]:
                ok, c = cv2.findChessboardCornersSB(f.image, BOARD, flags=SB_FLAGS)
                if not ok:
                    reasons["chessboard"]["findChessboardCornersSB found no board"] += 1
                    corners["opencv"].append(None)
                    corners["opencv_subpix"].append(None)
                    continue
                c = c.astype(np.float32)
                cs = cv2.cornerSubPix(f.image, c.copy(), (SUBPIX_WIN, SUBPIX_WIN), (-1, -1), SUBPIX_CRITERIA)
                truth = f.truth.features["target/corners"]
                for m, pts in (("opencv", c), ("opencv_subpix", cs)):
                    corners[m].append(pts)
                    record_points(nz, m, pts.reshape(-1, 2), truth)
                order_mismatch += bool(np.median(np.linalg.norm(c.reshape(-1, 2) - truth, axis=1)) > 5.0)
            for n in view_counts:
                log(f"  noise {nz:g}, {n} views: calibrating")
                for m in METHODS:
                    ta = tallies[n, nz, m]
                    if m == "labtool":
                        ta.det_fail += n - sum(dets[:n])
                        out = calibrate_labtool(frames["dodecagon"][j][:n], dets[:n], ta)
                    else:
                        ta.det_fail += sum(c is None for c in corners[m][:n])
                        out = calibrate_opencv(corners[m][:n], camera, obj)
                    ta.det_total += n
                    ta.outcomes.append(out)
                    if not out.ok:
                        calib_errors[m][out.message] += 1
                    e = out.errors
                    what = f"fx {e[0]:.3f}% fy {e[1]:.3f}% pp {e[2]:.2f} px k1 {e[3]:.4f}"
                    what = what if out.ok else out.message
                    log(f"    {m:13s} {what} ({out.seconds:.1f} s, {out.n_used} views used)")
        del frames

    # ---- calibration tables
    print()
    print(
        "Calibration error vs truth, mean over the trials that calibrated: |fx-fx_true|/fx_true (%), "
        "|fy-fy_true|/fy_true (%),"
    )
    print(
        "principal point (Euclidean px), |k1-k1_true|. fail = views not detected/views, "
        "calibrations that raised/trials."
    )
    print("ratio = OpenCV error / labtool error (> 1: labtool is more accurate).")
    print_table("opencv", view_counts, tallies)
    print()
    win = 2 * SUBPIX_WIN + 1
    print(f"The same with the SB corners refined by cv2.cornerSubPix ({win}x{win} window):")
    print_table("opencv_subpix", view_counts, tallies)

    print()
    print("Mean calibration time per call (s); labtool's includes its detection, OpenCV's does not:")
    for n in view_counts:
        ts = {m: np.mean([o.seconds for nz in NOISES for o in tallies[n, nz, m].outcomes]) for m in METHODS}
        print(f"  {n:2d} views: labtool {ts['labtool']:6.2f}   OpenCV calibrateCamera {ts['opencv']:6.3f}")

    print()
    print("Detected points vs truth, RMS px per view (nearest true point), median and max over views:")
    for nz in NOISES:
        parts = []
        for m, label in (("labtool", "dodecagon vertices"), ("opencv", "SB corners"),
                         ("opencv_subpix", "SB+cornerSubPix")):
            e = np.asarray(point_err[nz, m])
            parts.append(f"{label} {np.median(e):.3f} / {np.max(e):.3f}" if e.size else f"{label}: none")
        print(f"  noise {nz:g}: " + "; ".join(parts))
    for m in METHODS:
        for nz, k, worst in gross[m]:
            print(
                f"  gross error: {LABELS[m]}, noise {nz:g}: one view with {k} point(s) over {GROSS_PX:g} px "
                f"off, worst {worst:.1f} px (accepted by the detector)"
            )
    if order_mismatch:
        print(f"  note: {order_mismatch} SB detections came in another order than the layout's corners")

    print()
    print("Failures:")
    any_fail = False
    detectors = (("dodecagon", "labtool detect_polygon"), ("chessboard", "OpenCV findChessboardCornersSB"))
    for p, label in detectors:
        for why, k in reasons[p].most_common():
            any_fail = True
            print(f"  {label}: {k} frame(s): {why}")
    for m in METHODS:
        for why, k in calib_errors[m].most_common():
            any_fail = True
            print(f"  {m} calibration raised {k} time(s): {why}")
    dropped = Counter(why for (_, _, m), ta in tallies.items() if m == "labtool" for why in ta.dropped)
    for why, k in dropped.most_common():
        any_fail = True
        print(f"  labtool calibration left out {k} detected view(s) (counted over all view sets): {why}")
    if not any_fail:
        print("  none")

    # ---- detection timing
    print()
    n_t = min(len(timing_frames[p]) for p in PATTERNS)
    print(
        f"Detection time per {camera.image_size[0]}x{camera.image_size[1]} frame, median over {n_t} frames "
        f"(noise {NOISES[0]:g}) after a warm-up:"
    )
    log("timing detection")

    def median_ms(fn, images) -> float:
        fn(images[0])  # warm-up
        ts = []
        for img in images:
            t0 = time.perf_counter()
            fn(img)
            ts.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(ts))

    t_ours = median_ms(detect_polygon, timing_frames["dodecagon"][:n_t])
    print(f"  labtool detect_polygon (dodecagon)                       {t_ours:8.1f} ms")
    for flags, name in ((0, "0"), (SB_FLAGS, SB_FLAGS_NAME)):
        t_cv = median_ms(
            lambda img, fl=flags: cv2.findChessboardCornersSB(img, BOARD, flags=fl),
            timing_frames["chessboard"][:n_t],
        )
        label = f"cv2.findChessboardCornersSB flags={name}"
        print(f"  {label:56s} {t_cv:8.1f} ms   ratio OpenCV/labtool {t_cv / t_ours:5.2f}")
    print()
    print(f"total run time {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
