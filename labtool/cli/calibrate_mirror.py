"""``labtool calibrate display-mirror``: display-camera extrinsics through an annular mirror.

Wire it with ``register(calibrate_app)`` (adds the command to the ``calibrate`` group).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ._common import reports_errors


def _parse_radii(text: str) -> tuple[float, float]:
    from ..errors import InputError

    try:
        outer, inner = (float(v) for v in text.split(","))
    except ValueError:
        raise InputError(f"--radii {text!r}: expected OUTER,INNER in mm, e.g. 47.498,12.5") from None
    if not outer > inner > 0:
        raise InputError(f"--radii {text!r}: need OUTER > INNER > 0 (mm)")
    return outer, inner


def _parse_display(text: str) -> tuple[int, int]:
    from ..errors import InputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--display {text!r}: expected WxH in pixels, e.g. 1280x1024") from None
    if w < 2 or h < 2:
        raise InputError(f"--display {text!r}: the display needs at least 2x2 pixels")
    return w, h


def _read_camera(path: Path):
    from ..errors import InputError
    from ..models.camera import CameraModel

    if not path.is_file():
        raise InputError(
            f"{path}: no such camera model file", advice="give the JSON written by labtool calibrate"
        )
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not a camera model JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: not a camera model JSON (expected an object)")
    try:
        return CameraModel.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: malformed camera model ({exc})") from None


def _frame_files(folder: Path, n: int) -> list[Path]:
    from ..errors import InputError

    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder of frames")
    files = [folder / f"frame_{i:03d}.png" for i in range(n)]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise InputError(
            f"{folder}: {len(missing)} of the {n} frames are missing (first: {missing[0]})",
            advice="frame_000 black, frame_001 white, then the column and row Gray-code bits, each "
            "followed by its inverse",
        )
    if (folder / f"frame_{n:03d}.png").is_file():
        raise InputError(
            f"{folder}: more than the {n} frames a display of this size needs",
            advice="check --display (the resolution decides the number of Gray-code frames)",
        )
    return files


def print_result(data: dict) -> None:
    """Human-readable summary of a display-mirror result dictionary."""
    std = data.get("std", {})

    def vec(v, fmt: str = "{:+.4f}") -> str:
        return "(" + ", ".join(fmt.format(x) for x in v) + ")"

    typer.echo("display pose (X_cam = R X_display + T):")
    for row in data["R"]:
        typer.echo("  R  " + vec(row, "{:+.6f}"))
    typer.echo(f"  rvec {vec(data['rvec'])} rad   std {vec(std.get('rvec_rad', [0, 0, 0]), '{:.4f}')}")
    typer.echo(f"  T    {vec(data['T'], '{:+.3f}')} mm  std {vec(std.get('T_mm', [0, 0, 0]), '{:.3f}')}")
    typer.echo(
        f"mirror: normal {vec(data['mirror_normal'])}, distance {data['mirror_distance_mm']:.3f} mm, "
        f"pose angle {data['pose_angle_deg']:.1f} deg"
    )
    typer.echo(
        f"reprojection RMS {data['rms_px']:.3f} px over {data['n_correspondences']} correspondences "
        f"({data.get('n_outliers', 0)} outliers, {data.get('n_decoded_pixels', 0)} decoded pixels)"
    )


def register(calibrate_app: typer.Typer) -> None:
    """Add ``display-mirror`` to the ``labtool calibrate`` command group."""

    @calibrate_app.command("display-mirror")
    @reports_errors
    def display_mirror(
        camera: Path = typer.Option(..., "--camera", help="Camera model JSON (image_size, K, dist)."),
        frames: Path = typer.Option(..., "--frames", help="Folder of frame_000.png ... (see below)."),
        radii: str = typer.Option(..., "--radii", help="Mirror radii OUTER,INNER in mm, e.g. 47.498,12.5."),
        display: str = typer.Option(..., "--display", help="Display resolution WxH, e.g. 1280x1024."),
        pitch: float = typer.Option(..., "--pitch", min=1e-6, help="Display pixel pitch in mm, e.g. 0.264."),
        json_out: Path | None = typer.Option(None, "--json", help="Write the result as JSON to this file."),
    ) -> None:
        """Display pose through an annular planar mirror (Fu, Zhao, Xia & Liu).

        The camera cannot see the display; a planar annular mirror (a hard-disk platter) of
        known radii lies on a board with two orthogonal printed lines, the display reflected in
        it. FRAMES holds frame_000.png (display black), frame_001.png (white), then the column
        Gray-code bits most significant first, each followed by its inverse, then the row bits
        the same way. Result: X_cam = R X_display + T (mm), the display origin at its top-left
        pixel, x along columns, y along rows. Exit codes: 0 success, 2 bad input, 3 calibration
        failed (no mirror, occluded rim, lines not orthogonal or ambiguous, pose angle over 60
        degrees, display not visible, too few decoded pixels).
        """
        from ..imageio import read_image
        from ..mirror.annular import solve_display_pose
        from ..structured.graycode import frame_count

        outer_inner = _parse_radii(radii)
        w, h = _parse_display(display)
        cam = _read_camera(camera)
        files = _frame_files(frames, frame_count(w, h))
        images = [read_image(f) for f in files]
        result = solve_display_pose(cam, images, outer_inner, (w, h), pitch)
        data = result.to_dict()
        print_result(data)
        if json_out is not None:
            from .. import __version__

            data["frames"] = str(frames)
            data["camera_file"] = str(camera)
            data["generated_by"] = {"command": " ".join(sys.argv), "labtool": __version__}
            json_out.parent.mkdir(parents=True, exist_ok=True)
            json_out.write_text(json.dumps(data, indent=2))
            typer.echo(f"wrote {json_out}")
