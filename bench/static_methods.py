"""Benchmark: the book's three static calibrations and OpenCV's chessboard on the same poses.

Point-level simulation (spec static-calibration 0.7, no rendering): the book's camera
``K = [1000 2 200; 0 900 100; 0 0 1]``; per run 10 random poses (tilt 20-60 degrees, azimuth and
roll uniform, distance 8-12 pattern units, look-at point within 1 unit of the origin); every
method sees the same poses and the same noise level, i.i.d. Gaussian on u and v:

* dodecagon (3.2): the 12 vertices of a regular dodecagon of circumradius 3, random phase;
* intersecting circles (3.3): 20 random contour points on each of two circles of radius 2.5
  centred at (-1.5, 0) and (1.5, 0);
* concentric circles (3.4): 20 random contour points on each of two circles of radii 1 and 3;
* chessboard (OpenCV ``calibrateCamera``): the 9 x 6 inner corners of
  :func:`labtool.patterns.chessboard.chessboard_layout`, scaled to squares of 0.6 units (within
  radius 3), distortion fixed at zero; OpenCV has no skew parameter, so its ``s`` error is the
  true skew (2 px) and the skew's effect leaks into its other parameters.

The book's methods are linear (no refinement) with all five intrinsics free. Prints the mean
absolute errors of fu, fv, s, u0, v0 (px) per method and noise level (0-1.5 px, 50 runs each),
then the error of the imaged concentric centre (the pencil eigenproblem, 3.4.2) against the
naive outer-ellipse centre and the centroid of the annulus blob, at fixed tilts of 30-60 degrees.

    /work/venv/bin/python bench/static_methods.py [--runs 50] [--seed 0] [--quick]

Results go to stdout, progress to stderr; nothing is cached.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import cv2
import numpy as np

from labtool import geometry as g
from labtool.calib.circles import CircleView, linear_intersecting_calibration
from labtool.calib.concentric import linear_concentric_calibration
from labtool.calib.polygon import linear_polygon_calibration
from labtool.calib.views import PolygonView
from labtool.errors import DegenerateInputError
from labtool.patterns.chessboard import chessboard_layout
from labtool.sim.protocols import spec_protocol_pose

K_TRUE = np.array([[1000.0, 2.0, 200.0], [0.0, 900.0, 100.0], [0.0, 0.0, 1.0]])
TRUE = np.array([1000.0, 900.0, 2.0, 200.0, 100.0])  # fu, fv, s, u0, v0
IMAGE_SIZE = (401, 201)  # only centres the coordinate normalisation on (200, 100)
METHODS = ("dodecagon", "intersecting", "concentric", "chessboard")
NOISES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
N_VIEWS = 10
N_POINTS = 20


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def protocol_pose(
    rng: np.random.Generator, tilt_deg: float | None = None, far: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """A pose ``x_cam = R X + t`` of spec 0.7 (tilt drawn in 20-60 degrees unless given; the
    distance 8-12 units times ``far``)."""
    return spec_protocol_pose(rng, (20.0, 60.0) if tilt_deg is None else tilt_deg, (8.0 * far, 12.0 * far))


def project(R: np.ndarray, t: np.ndarray, XY: np.ndarray) -> np.ndarray:
    x = (np.c_[XY, np.zeros(len(XY))] @ R.T + t) @ K_TRUE.T
    return x[:, :2] / x[:, 2:]


def circle_points(rng, R, t, centre, r, n, sigma) -> np.ndarray:
    a = rng.uniform(0, 2 * np.pi, n)
    uv = project(R, t, np.c_[centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)])
    return uv + rng.normal(0, sigma, uv.shape) if sigma > 0 else uv


def params(K: np.ndarray) -> np.ndarray:
    return np.array([K[0, 0], K[1, 1], K[0, 1], K[0, 2], K[1, 2]])


def one_run(rng: np.random.Generator, sigma: float, corners: np.ndarray) -> dict[str, np.ndarray | None]:
    """The four calibrations of one run (10 shared poses); None where a method failed."""
    poses = [protocol_pose(rng) for _ in range(N_VIEWS)]
    noise = (lambda uv: uv + rng.normal(0, sigma, uv.shape)) if sigma > 0 else (lambda uv: uv)
    out: dict[str, np.ndarray | None] = {}
    phase = rng.uniform(0, 2 * np.pi)
    ang = phase + 2 * np.pi * np.arange(12) / 12
    V = 3.0 * np.c_[np.cos(ang), np.sin(ang)]
    jobs = {
        "dodecagon": lambda: linear_polygon_calibration(
            [PolygonView(f"v{i}", noise(project(R, t, V))) for i, (R, t) in enumerate(poses)],
            IMAGE_SIZE,
            zero_skew=False,
        )[0],
        "intersecting": lambda: linear_intersecting_calibration(
            [
                CircleView(
                    f"v{i}",
                    [circle_points(rng, R, t, c, 2.5, N_POINTS, sigma) for c in ((-1.5, 0), (1.5, 0))],
                )
                for i, (R, t) in enumerate(poses)
            ],
            IMAGE_SIZE,
            zero_skew=False,
        )[0],
        "concentric": lambda: linear_concentric_calibration(
            [
                CircleView(
                    f"v{i}", [circle_points(rng, R, t, (0, 0), r, N_POINTS, sigma) for r in (1.0, 3.0)]
                )
                for i, (R, t) in enumerate(poses)
            ],
            IMAGE_SIZE,
            zero_skew=False,
        )[0],
        "chessboard": lambda: opencv_chessboard(poses, corners, noise),
    }
    for name, job in jobs.items():
        try:
            out[name] = np.abs(params(job()) - TRUE)
        except (DegenerateInputError, cv2.error):
            out[name] = None
    return out


def opencv_chessboard(poses, corners: np.ndarray, noise) -> np.ndarray:
    obj = [np.c_[corners, np.zeros(len(corners))].astype(np.float32) for _ in poses]
    img = [noise(project(R, t, corners)).astype(np.float32).reshape(-1, 1, 2) for R, t in poses]
    flags = cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    _, K, *_ = cv2.calibrateCamera(obj, img, IMAGE_SIZE, None, None, flags=flags)
    return K


def sweep(runs: int, seed: int, noises) -> None:
    corners = chessboard_layout(9, 6, 20.0).features["corners"] * (0.6 / 20.0)
    print(f"\n## Calibration errors: mean |error| over {runs} runs of {N_VIEWS} views (px)")
    print("points per view: dodecagon 12 vertices, circles 2 x 20 contour points, chessboard 54 corners")
    print(f"{'sigma':>5}  {'method':<13} {'fu':>7} {'fv':>7} {'s':>7} {'u0':>7} {'v0':>7}  failed")
    for sigma in noises:
        rng = np.random.default_rng([seed, round(sigma * 100)])
        errs: dict[str, list] = {m: [] for m in METHODS}
        fails = dict.fromkeys(METHODS, 0)
        t0 = time.perf_counter()
        for _ in range(runs):
            for m, e in one_run(rng, sigma, corners).items():
                if e is None:
                    fails[m] += 1
                else:
                    errs[m].append(e)
        log(f"sigma {sigma}: {time.perf_counter() - t0:.1f} s")
        for m in METHODS:
            mean = np.mean(errs[m], axis=0) if errs[m] else np.full(5, np.nan)
            fmt = ".1e" if sigma == 0 else ".2f"
            cells = " ".join(f"{v:>7{fmt}}" for v in mean)
            print(f"{sigma:>5.2f}  {m:<13} {cells}  {fails[m]}/{runs}")


def centre_errors(n_images: int, seed: int) -> None:
    print(f"\n## Imaged concentric centre: mean error (px) over {n_images} images per tilt, radii 1 and 3")
    print("distance 8-12 (spec 0.7, outer circle ~300 px) and 24-36 units (~100 px)")
    head = ("pencil (3.15)", "outer ellipse", "annulus blob")
    print(f"{'dist':>5} {'tilt':>4} {'sigma':>5}  " + " ".join(f"{h:>13}" for h in head))
    for far in (1.0, 3.0):
        for tilt in (30.0, 40.0, 50.0, 60.0):
            for sigma in (0.0, 0.5, 1.0):
                rng = np.random.default_rng([seed, int(tilt), round(sigma * 100), int(far)])
                e = np.zeros(3)
                for _ in range(n_images):
                    R, t = protocol_pose(rng, tilt, far)
                    truth = project(R, t, np.zeros((1, 2)))[0]
                    pts = [circle_points(rng, R, t, (0, 0), r, N_POINTS, sigma) for r in (1.0, 3.0)]
                    E_in, E_out = (g.fit_conic(p) for p in pts)
                    pep = g.concentric_centre(E_in, E_out).centre
                    c_in, a_in, b_in, _ = g.ellipse_parameters(E_in)
                    c_out, a_out, b_out, _ = g.ellipse_parameters(E_out)
                    A_in, A_out = a_in * b_in, a_out * b_out
                    blob = (A_out * c_out - A_in * c_in) / (A_out - A_in)  # centroid of the ring's area
                    e += [np.linalg.norm(x - truth) for x in (pep, c_out, blob)]
                e /= n_images
                fmt = ".1e" if sigma == 0 else ".3f"
                dist = "8-12" if far == 1 else "24-36"
                print(
                    f"{dist:>5} {tilt:>4.0f} {sigma:>5.2f}  {e[0]:>13{fmt}} {e[1]:>13{fmt}} {e[2]:>13{fmt}}"
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=50, help="runs (of 10 views) per noise level")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="10 runs at sigma 0, 0.5, 1.5")
    args = ap.parse_args()
    runs = 10 if args.quick else args.runs
    noises = (0.0, 0.5, 1.5) if args.quick else NOISES
    print("# Static calibration methods (Zhang & Li ch. 3) on the book's simulated camera")
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
        f"Python {platform.python_version()}, "
        f"numpy {np.__version__}, OpenCV {cv2.__version__}; seed {args.seed}"
    )
    print("camera K = [1000 2 200; 0 900 100; 0 0 1]; poses per spec 0.7 (tilt 20-60 deg, distance 8-12)")
    t0 = time.perf_counter()
    sweep(runs, args.seed, noises)
    centre_errors(50 if args.quick else 200, args.seed)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
