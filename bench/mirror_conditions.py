"""Benchmark: display-camera extrinsics through the annular mirror under camera responses.

The acceptance of issue 10 for the display-mirror method: "rotation within 0.3 degrees and
translation within 1 mm on 5 poses, linear and sRGB response", on boards with thin printed
lines. Each pose is a mirror pose of the simulated lab (:func:`labtool.sim.mirror_rig.lab_rig`:
the 1280x960 lab camera, f 1100 px, k1 -0.1; a 1280x1024 display of pitch 0.264 mm about
0.5 m away, out of view; a hard-disk platter, radii 47.498/12.5 mm), pose angles 22-54 degrees,
on a board printed with thin strokes:

* ``square``: a 150 mm square with its diagonals, all strokes joined at the corners (the
  diagonals run under the mirror);
* ``plus``: two orthogonal strokes crossing at their middles beside the mirror
  (:func:`labtool.sim.mirror.plus_segments`).

Stroke widths 1.5, 2 and 3 mm, in-plane angles 15-60 degrees. The whole Gray-code frame set
(black, white, 42 Gray-code frames; supersampled 4x4, blur 0.7 px, noise 2 grey levels) is
rendered once per pose and encoded with every response (``linear``, ``srgb``, ``gamma2.2``;
the same linear image, each response its own noise draw;
:func:`labtool.sim.mirror_scene.synthesize_mirror_frame_sets`). ``--shading`` adds a light
gradient (0.6 to 1.4 across the image). The detectors never see the response: they estimate it
from the image.

Per pose and response it prints: the rotation error (deg) and translation error (mm) of the
solved display pose against the truth; the reported one-sigma std (rotation: the norm of the
rotation vector's std in deg; translation: the norm of T's std in mm) and ``z``, the error over
the std; the errors of the mirror distance ``d`` (mm) and normal (deg); the rim edge bias (the
mean signed distance, px, of the detected rim points to the true rim ellipse, positive outwards;
undistorted pixels; the rims as the solver located them); the camera response exponent the
solver estimated from the frames (``gamma``); the solve time (s); and whether the bound holds
(rotation < 0.3 deg and translation < 1 mm).

    .venv/bin/python bench/mirror_conditions.py                       # 5 poses x 3 responses
    .venv/bin/python bench/mirror_conditions.py --responses linear,srgb --shading
    .venv/bin/python bench/mirror_conditions.py --small --poses 0,2   # the tests' 640x480 camera

Results go to stdout, progress to stderr; nothing is cached.
"""

# Single-threaded BLAS for comparable timings (set before numpy loads).
import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

# ruff: noqa: E402
import argparse
import platform
import sys
import time

BOUND_ROT_DEG = 0.3
BOUND_T_MM = 1.0
POSES = [(22.0, -30.0), (30.0, 25.0), (38.0, -15.0), (46.0, 30.0), (54.0, 0.0)]  # (pose angle, x mm)
BOARDS = [
    ("square", 15.0, 1.5),
    ("plus", 60.0, 2.0),
    ("square", 35.0, 3.0),
    ("plus", 20.0, 1.5),
    ("square", 55.0, 2.0),
]
RESPONSES = ("linear", "srgb", "gamma2.2")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--responses", default=",".join(RESPONSES), help=f"comma list of {', '.join(RESPONSES)}")
    ap.add_argument("--poses", default="0,1,2,3,4", help="comma list of pose indices 0-4")
    ap.add_argument("--shading", action="store_true", help="a light gradient 0.6-1.4 across the image")
    ap.add_argument(
        "--small", action="store_true", help="the tests' 640x480 camera (f 550 px, no distortion)"
    )
    ap.add_argument("--seed", type=int, default=10, help="pose k renders with seed + k")
    args = ap.parse_args(argv)
    responses = [s.strip() for s in args.responses.split(",")]
    if any(r not in RESPONSES for r in responses):
        raise SystemExit(f"unknown response in {args.responses!r}; use {', '.join(RESPONSES)}")
    poses = [int(k) for k in args.poses.split(",")]

    import numpy as np

    from labtool.errors import LabtoolError
    from labtool.geometry import angle_between_rotations, sampson_distance
    from labtool.mirror import solve_display_pose
    from labtool.mirror.plane import fit_rim_conic
    from labtool.mirror.rims import detect_rims
    from labtool.models.camera import CameraModel
    from labtool.sim.datasets import default_camera
    from labtool.sim.imaging.sensor import light_gradient, response
    from labtool.sim.mirror import plus_segments, square_segments
    from labtool.sim.mirror_rig import lab_rig
    from labtool.sim.mirror_scene import build_mirror_scene, synthesize_mirror_frame_sets
    from labtool.sim.render import RenderSettings

    encoders = {
        "linear": None,
        "srgb": lambda x: response(x, "srgb"),
        "gamma2.2": lambda x: response(x, "gamma", 2.2),
    }
    if args.small:
        cam = CameraModel(
            np.array([[550.0, 0, 319.5], [0, 550.0, 239.5], [0, 0, 1]]), np.zeros(5), (640, 480)
        )
    else:
        cam = default_camera()
    settings = RenderSettings()
    print("# Display-mirror extrinsics under camera responses (issue 10)")
    print(f"generated on {time.strftime('%Y-%m-%d %H:%M:%S')} with {' '.join(sys.argv)}")
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, python {platform.python_version()}")
    print(
        f"camera: {cam.image_size[0]}x{cam.image_size[1]}, fx {cam.fx:.1f}, k1 {cam.dist[0]:g}; "
        f"render: supersample {settings.supersample}, blur {settings.blur_px} px, "
        f"noise {settings.noise_grey} grey; "
        f"shading {'0.6-1.4' if args.shading else 'none'}; seeds {args.seed}+pose"
    )
    print(f"bound: rotation < {BOUND_ROT_DEG} deg and translation < {BOUND_T_MM} mm")
    print()
    head = (
        f"{'pose':>4} {'angle':>5} {'board':>16} {'response':>8} | {'rot deg':>7} {'T mm':>6} | "
        f"{'std rot':>7} {'std T':>6} {'z T':>5} | {'d mm':>6} {'n deg':>6} | {'rim out':>7} {'rim in':>6} "
        f"{'gamma':>5} | {'s':>4}  bound"
    )
    print(head)
    print("-" * len(head))
    t_start = time.perf_counter()
    fails: list[str] = []
    for k in poses:
        angle, x = POSES[k]
        kind, board_angle, width = BOARDS[k]
        rig = lab_rig(angle, x_mm=x, camera=cam)
        if kind == "square":
            rig.line_segments = square_segments(150.0, board_angle, gap_mm=0.0)
        else:
            rig.line_segments = plus_segments(board_angle)
        scene = build_mirror_scene(rig)
        scene.find("board").line_width_mm = width
        shading = light_gradient(cam.image_size, 0.4, 30.0) if args.shading else None
        t0 = time.perf_counter()
        sets = synthesize_mirror_frame_sets(
            rig,
            settings,
            np.random.default_rng(args.seed + k),
            [encoders[r] for r in responses],
            scene=scene,
            shading=shading,
        )
        t_render = time.perf_counter() - t0
        log(f"pose {k}: rendered {len(responses)} frame sets in {t_render:.1f} s")
        # the true rims as conics in undistorted pixels
        true_rims = []
        for r in rig.radii:
            th = np.linspace(0, 2 * np.pi, 360, endpoint=False)
            X = rig.plane_point(r * np.c_[np.cos(th), np.sin(th)]) @ cam.K.T
            true_rims.append(fit_rim_conic(X[:, :2] / X[:, 2:]))
        board = f"{kind} {board_angle:g}d {width:g}mm"
        for name, fs in zip(responses, sets, strict=True):
            t1 = time.perf_counter()
            try:
                res = solve_display_pose(cam, fs.frames, rig.radii, rig.display_size, rig.pitch_mm)
            except LabtoolError as err:
                print(f"{k:>4} {angle:5.1f} {board:>16} {name:>8} | failed: {type(err).__name__}: {err}")
                fails.append(f"pose {k} {name}: {type(err).__name__}")
                continue
            t_solve = time.perf_counter() - t1
            rot = float(np.degrees(angle_between_rotations(res.R, rig.R_display)))
            dT = float(np.linalg.norm(res.T - rig.T_display))
            s_rot = float(np.degrees(np.linalg.norm(res.std.get("rvec_rad", np.full(3, np.nan)))))
            s_T = float(np.linalg.norm(res.std.get("T_mm", np.full(3, np.nan))))
            dd = res.plane.d - rig.d
            dn = float(np.degrees(np.arccos(min(1.0, float(res.plane.n @ rig.n)))))
            gamma = float(res.extra.get("response_gamma", float("nan")))
            rims = detect_rims(fs.frames[0], cam, **({"response_gamma": gamma} if np.isfinite(gamma) else {}))
            bias = []
            for rim, Et in zip((rims.outer, rims.inner), true_rims, strict=True):
                und = cam.undistort_pixels(rim.points) if np.any(cam.dist) else rim.points
                bias.append(float(np.mean(sampson_distance(Et, und))))
            ok = rot < BOUND_ROT_DEG and dT < BOUND_T_MM
            if not ok:
                fails.append(f"pose {k} {name}: rot {rot:.3f} deg, T {dT:.2f} mm")
            print(
                f"{k:>4} {angle:5.1f} {board:>16} {name:>8} | {rot:7.4f} {dT:6.3f} | {s_rot:7.4f} {s_T:6.3f} "
                f"{dT / s_T:5.1f} | {dd:+6.3f} {dn:6.4f} | {bias[0]:+7.3f} {bias[1]:+6.3f} {gamma:5.2f} | "
                f"{t_solve:4.1f}  {'ok' if ok else 'FAIL'}",
                flush=True,
            )
    total = time.perf_counter() - t_start
    print()
    print(
        f"{'all within the bound' if not fails else f'{len(fails)} outside the bound: ' + '; '.join(fails)}"
    )
    print(f"total {total:.0f} s")
    return 0 if not fails else 1


if __name__ == "__main__":
    sys.exit(main())
