"""``labtool sim ...``: render views from the simulated lab, with their ground truth."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer

from ._common import reports_errors

sim_app = typer.Typer(
    help="Render images from the simulated lab (known camera, poses and noise).", no_args_is_help=True
)


@sim_app.command("views")
@reports_errors
def views(
    out: Path = typer.Argument(..., help="Folder to write view_NNN.png and truth.json into."),
    n: int = typer.Option(10, "--n", min=1, max=200, help="Number of views."),
    seed: int = typer.Option(0, "--seed", help="Seed of poses, clutter and noise."),
    pattern: str = typer.Option("dodecagon", "--pattern", help="Pattern to render (dodecagon)."),
    noise: float = typer.Option(2.0, "--noise", min=0, help="Sensor noise, grey levels (sigma)."),
    blur: float = typer.Option(0.7, "--blur", min=0, help="Optical blur, px (Gaussian sigma)."),
    k1: float = typer.Option(-0.1, "--k1", help="Radial distortion of the simulated lens."),
    clutter: bool = typer.Option(
        True, "--clutter/--no-clutter", help="A cluttered background behind the sheet."
    ),
    circumradius_mm: float = typer.Option(80.0, "--circumradius-mm", min=1, help="Printed dodecagon size."),
) -> None:
    """Render N views of a printed pattern tilted 20-60 degrees, with ground truth in truth.json.

    The simulated camera is 1280x960 with f about 1100 px. Calibrate the result with
    `labtool calibrate dodecagon OUT` and compare with truth.json.
    """
    from ..errors import InputError
    from ..imageio import write_image_atomic
    from ..sim.datasets import dodecagon_views
    from ..sim.render import RenderSettings

    if pattern != "dodecagon":
        raise InputError(f"unknown pattern {pattern!r}", advice="use dodecagon")
    from ..sim.datasets import default_camera

    vs = dodecagon_views(
        n,
        seed,
        circumradius_mm=circumradius_mm,
        camera=default_camera(k1=k1),
        settings=RenderSettings(noise_grey=noise, blur_px=blur),
        clutter=clutter,
    )
    out.mkdir(parents=True, exist_ok=True)
    truth = {
        "camera": vs.camera.to_dict(),
        "seed": seed,
        "noise_grey": noise,
        "blur_px": blur,
        "circumradius_mm": circumradius_mm,
        "views": [],
    }
    for i, f in enumerate(vs.frames):
        name = f"view_{i:03d}.png"
        write_image_atomic(out / name, f.image)
        R, t = f.truth.poses["target"]
        truth["views"].append(
            {
                "file": name,
                "R_cam_target": R.tolist(),
                "t_cam_target_mm": t.tolist(),
                "vertices_px": f.truth.features["target/vertices"].tolist(),
            }
        )
        print(f"rendered {i + 1}/{n}: {name}", file=sys.stderr, flush=True)
    (out / "truth.json").write_text(json.dumps(truth, indent=2))
    typer.echo(f"wrote {n} views and truth.json to {out}")
