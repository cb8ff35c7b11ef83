"""``labtool calibrate ...``: camera calibration from images of a printed pattern."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ._common import reports_errors

calibrate_app = typer.Typer(help="Calibrate a camera from images of a printed pattern.", no_args_is_help=True)


@calibrate_app.command("dodecagon")
@reports_errors
def dodecagon(
    images: list[Path] = typer.Argument(
        ..., help="Image files and/or folders of images (png, jpg, tif, ...)."
    ),
    json_out: Path | None = typer.Option(None, "--json", help="Write the calibration as JSON to this file."),
    fix_skew: bool = typer.Option(
        True, "--fix-skew/--no-fix-skew", help="Hold the skew at 0 (modern sensors)."
    ),
    k3: bool = typer.Option(False, "--k3/--no-k3", help="Also estimate the sixth-order radial term k3."),
    circumradius_mm: float = typer.Option(
        80.0, "--circumradius-mm", min=0.001, help="Printed circumradius (scale of the reported poses only)."
    ),
    linear_only: bool = typer.Option(
        False, "--linear-only", help="Stop at the book's linear solution (no lens model)."
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress lines on stderr."),
) -> None:
    """Calibrate from views of the printed dodecagon (Zhang & Li 3.2), then refine K and distortion.

    Take 10-20 views of the whole sheet, tilted 20-60 degrees about different axes and covering
    the image corners. Each view is detected (12 sub-pixel vertices); unusable views are listed
    with the reason. Exit codes: 0 success, 2 bad input (unreadable file, no images),
    3 calibration failed (too few usable views, degenerate poses).
    """
    from ..calib.dodecagon import calibrate_dodecagon_images
    from ..calib.refine import RefineOptions
    from ..imageio import list_images, read_image
    from .report import print_calibration

    files = list_images(images)
    arrays = [read_image(f) for f in files]

    def progress(msg: str, frac: float) -> None:
        if not quiet:
            print(f"[{frac * 100:3.0f}%] {msg}", file=sys.stderr, flush=True)

    result = calibrate_dodecagon_images(
        arrays,
        [f.name for f in files],
        circumradius_mm=circumradius_mm,
        options=RefineOptions(fix_skew=fix_skew, k3=k3),
        refine=not linear_only,
        progress=progress,
    )
    data = result.to_dict()
    print_calibration(data)
    if json_out is not None:
        data["files"] = [str(f) for f in files]
        for v, f in zip(data["views"], files, strict=True):
            v["file"] = str(f)
        data["generated_by"] = {"command": " ".join(sys.argv), "labtool": _version()}
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(data, indent=2))
        typer.echo(f"wrote {json_out}")


def _version() -> str:
    from .. import __version__

    return __version__
