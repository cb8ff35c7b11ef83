"""``labtool undistort``: write lens-corrected images, with an optional plumb-line check.

Register on the main app with :func:`register` (``labtool/cli/__init__.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from ._common import reports_errors


def register(app: typer.Typer) -> None:
    """Add the ``undistort`` command to ``app``."""
    app.command("undistort")(undistort)


@reports_errors
def undistort(
    images: list[Path] = typer.Argument(..., help="Image files and/or folders of images."),
    model: Path = typer.Option(
        ...,
        "--model",
        "-m",
        help="A calibration JSON: from 'labtool calibrate lines' (the book's model, "
        "or OpenCV's with --camera) or any camera JSON with K and dist (e.g. 'calibrate dodecagon').",
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Folder for the corrected images (created if needed)."),
    use: str = typer.Option(
        "auto",
        "--use",
        help="'opencv' (K and dist), 'book' (the six-parameter line model) or 'auto' "
        "(OpenCV's when the JSON has K and dist, else the book's).",
    ),
    check: bool = typer.Option(
        False,
        "--check",
        help="Plumb-line check: detect the extended-edge dodecagon in each image and "
        "report the straightness of its lines before and after the correction.",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress lines on stderr."),
) -> None:
    """Correct lens distortion in images: every output pixel is looked up in a table built once
    per image size (book 3.6). Outputs are PNG files named like the inputs, in --out.
    Exit codes: 0 success, 2 bad input (unreadable file or model), 3 check found no lines.
    """
    from ..calib.distortion_lines import BookDistortion, undistort_image, undistortion_maps
    from ..errors import InputError
    from ..imageio import list_images, read_image, write_image_atomic
    from ..models.camera import CameraModel
    from .calibrate import _read_json

    data = _read_json(model)
    has_cv = data.get("K") is not None and data.get("dist") is not None
    if use not in ("auto", "opencv", "book"):
        raise InputError(f"unknown --use {use!r}", advice="use 'auto', 'opencv' or 'book'")
    kind = ("opencv" if has_cv else "book") if use == "auto" else use
    if kind == "opencv" and not has_cv:
        raise InputError(
            f"{model}: no K and dist in the model", advice="calibrate with --camera, or --use book"
        )
    if kind == "book" and "distortion_model" not in data:
        raise InputError(
            f"{model}: no line-based distortion model", advice="use 'labtool calibrate lines' first"
        )
    book = BookDistortion.from_dict(data["distortion_model"]) if kind == "book" else None
    cam = CameraModel.from_dict(data) if kind == "opencv" else None
    files = list_images(images)
    out.mkdir(parents=True, exist_ok=True)
    maps: dict[tuple[int, int], tuple] = {}
    for k, f in enumerate(files):
        img = read_image(f)
        size = (int(img.shape[1]), int(img.shape[0]))
        if size not in maps:
            maps[size] = undistortion_maps(book, size) if book is not None else _opencv_maps(cam, size)
        dst = out / (f.stem + ".png")
        write_image_atomic(dst, undistort_image(img, maps[size]))
        line = f"wrote {dst}"
        if check:
            before, after = _plumb_line(img, book, cam)
            line += f": straightness {before:.3f} px -> {after:.3f} px"
        typer.echo(line)
        if not quiet:
            print(f"[{100 * (k + 1) / len(files):3.0f}%] {f.name}", file=sys.stderr, flush=True)


def _opencv_maps(cam, size: tuple[int, int]):
    """Look-up tables for OpenCV's model: the real pixel of every ideal pixel (same K)."""
    import numpy as np

    from ..models.camera import CameraModel, distort_normalised

    c = CameraModel(cam.K, cam.dist, size)
    w, h = size
    uu, vv = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    src = c.normalised_to_pixels(distort_normalised(c.pixels_to_normalised(np.stack([uu, vv], -1)), c.dist))
    return src[..., 0].astype(np.float32), src[..., 1].astype(np.float32)


def _plumb_line(img, book, cam) -> tuple[float, float]:
    """Straightness (px) of the extended-edge dodecagon's lines before and after correction."""
    from ..detect.lines import detect_extended_edges, straightness
    from ..errors import DegenerateInputError

    det = detect_extended_edges(img)
    if not det.ok:
        raise DegenerateInputError(
            f"plumb-line check: {det.reason}", advice="photograph the extended-edge pattern"
        )
    groups = [ln.all_points() for ln in det.lines]
    correct = book.correct if book is not None else cam.undistort_pixels
    return straightness(groups)[0], straightness([correct(p) for p in groups])[0]
