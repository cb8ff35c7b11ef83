"""Benchmark: Gray-code decoding against the memory-bound floor of reading the same frames.

A 1920x1080 camera watches a 1920x1080 display (the full frame set: black, white and the
column and row bits with their inverses, 46 frames of 2 MB). The frames are synthesised
directly, without ray casting: each camera pixel sees the display through a mild homography
(about 1 display pixel per camera pixel), intensity ``40 + 0.7 P + N(0, 2^2)`` (spec §9.2),
uint8. Timed, best of ``--repeat``:

- ``decode``: :func:`labtool.structured.graycode.decode` (bits, reliability, binary codes,
  bit-error and contrast maps);
- ``correspondences``: :func:`labtool.structured.graycode.correspondences` on its result;
- ``floor``: one plain numpy pass over the same frames (``frame.max()`` of each frame, which
  reads every byte once and writes nothing).

    /work/venv/bin/python bench/graycode.py [--repeat 5] [--width 1920 --height 1080]

Prints the machine, the three times (wall clock and CPU of this process, best of ``--repeat``)
and the ratio decode / floor. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from labtool.structured import graycode


def synthesize(width: int, height: int, rng: np.random.Generator) -> list[np.ndarray]:
    """The camera's view of the frame set (camera size = display size)."""
    H = np.array([[1.02, 0.03, -15.0], [-0.02, 0.99, 12.0], [1e-6, -2e-6, 1.0]])  # camera -> display
    vv, uu = np.mgrid[0:height, 0:width].astype(np.float64)
    p = np.stack([uu, vv, np.ones_like(uu)], -1) @ H.T
    m = np.rint(p[..., 0] / p[..., 2]).astype(np.int64)
    n = np.rint(p[..., 1] / p[..., 2]).astype(np.int64)
    seen = (m >= 0) & (m < width) & (n >= 0) & (n < height)
    idx = np.where(seen, n * width + m, 0)
    noise = rng.normal(0.0, 2.0, (8, height, width)).astype(np.float32)  # recycled noise fields
    frames = []
    for k, pat in enumerate(graycode.patterns(width, height)):
        img = 40.0 + np.where(seen, 0.7 * pat.reshape(-1)[idx], 0.0) + noise[k % 8]
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return frames


def best_time(fn, repeat: int) -> tuple[float, float, object]:
    """Best wall-clock and best CPU time (s) of ``repeat`` calls, and the last result. The CPU
    time of this process is the fairer figure on a machine shared with other work."""
    best, best_cpu, out = np.inf, np.inf, None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return best, best_cpu, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=1080)
    args = ap.parse_args()
    W, H = args.width, args.height
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"python {platform.python_version()}, numpy {np.__version__}"
    )
    print("synthesising frames ...", file=sys.stderr, flush=True)
    frames = synthesize(W, H, np.random.default_rng(0))
    mb = sum(f.nbytes for f in frames) / 1e6
    print(f"frame set: {len(frames)} frames of {W}x{H} uint8 ({mb:.0f} MB), display {W}x{H}")

    def floor() -> int:
        return sum(int(f.max()) for f in frames)

    t_floor, c_floor, _ = best_time(floor, args.repeat)
    print("decoding ...", file=sys.stderr, flush=True)
    t_dec, c_dec, dec = best_time(lambda: graycode.decode(frames, W, H), args.repeat)
    t_corr, c_corr, corr = best_time(lambda: graycode.correspondences(dec), args.repeat)
    print(
        f"decoded pixels: {dec.n_valid} of {W * H} ({100 * dec.n_valid / (W * H):.1f} %), lowest bits "
        f"{dec.columns.lowest_bit}/{dec.rows.lowest_bit}, {len(corr)} correspondences"
    )
    print("                                         wall ms    cpu ms")
    print(
        f"floor (one numpy pass over the frames): {1e3 * t_floor:8.1f}  {1e3 * c_floor:8.1f}"
        f"   ({mb / t_floor / 1e3:.1f} GB/s)"
    )
    print(f"decode:                                 {1e3 * t_dec:8.1f}  {1e3 * c_dec:8.1f}")
    print(f"correspondences:                        {1e3 * t_corr:8.1f}  {1e3 * c_corr:8.1f}")
    print(f"ratio decode / floor: {t_dec / t_floor:.1f} (wall), {c_dec / max(c_floor, 1e-9):.1f} (cpu)")


if __name__ == "__main__":
    main()
