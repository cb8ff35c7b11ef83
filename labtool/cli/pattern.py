"""``labtool pattern ...``: printable calibration patterns at exact physical scale.

Heavy modules (numpy, reportlab, cv2) are imported inside the command bodies so that
``labtool --help`` stays instant.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from ._common import reports_errors

pattern_app = typer.Typer(
    help=(
        "Write printable calibration patterns at exact physical scale (PDF, SVG or PNG). "
        "Print them at 100 % (actual size, no fit-to-page) and check the scale bar with a ruler."
    ),
    no_args_is_help=True,
)


class Paper(StrEnum):
    """Paper sizes the patterns are laid out for (see ``labtool.patterns.PAPER_SIZES_MM``)."""

    a4 = "a4"
    letter = "letter"
    a3 = "a3"


_DODECAGON_HELP = (
    "Write the regular-dodecagon target (Zhang & Li 3.2.1): a filled black dodecagon with flat "
    "top and bottom, a 100 mm scale bar with 10 mm ticks, and its parameters in the margin."
    "\n\n"
    'Print at 100 % ("actual size"); turn off "fit to page", "shrink to printable area" and any '
    "borderless scaling. Then measure the scale bar: it must read 100.0 mm. If it does not, the "
    "printer scaled the sheet: fix the print settings, or measure the printed side and use that "
    "length in calibration. Glue the sheet flat on a rigid board."
    "\n\n"
    "Example: labtool pattern dodecagon --circumradius-mm 80 --paper a4 -o dodecagon.pdf"
)


@pattern_app.command(
    "dodecagon",
    help=_DODECAGON_HELP,
    short_help="Regular dodecagon with a 100 mm scale bar (PDF, SVG or PNG).",
)
@reports_errors
def dodecagon(
    output: Annotated[
        Path,
        typer.Option(
            "--output",
            "-o",
            help="File to write; the suffix picks the format: .pdf (vector, recommended), .svg "
            "(vector) or .png (raster at --dpi). The folder must exist; a file is overwritten.",
            show_default=False,
        ),
    ],
    circumradius_mm: Annotated[
        float,
        typer.Option(
            "--circumradius-mm",
            help="Circumradius R of the dodecagon in mm (centre to vertex). The side is "
            "2 R sin 15 deg = 0.5176 R; across the flats is 2 R cos 15 deg = 1.9319 R. "
            "It must fit inside 10 mm margins above the scale bar; if it does not, the error "
            "names the largest R that does.",
        ),
    ] = 80.0,
    paper: Annotated[Paper, typer.Option("--paper", help="Sheet size.", case_sensitive=False)] = Paper.a4,
    extended_edges: Annotated[
        bool,
        typer.Option(
            "--extended-edges",
            help="Continue every side as a line up to the sheet margin (book Fig. 3.18), "
            "for line-based distortion estimation ('labtool calibrate lines').",
        ),
    ] = False,
    edge_width_mm: Annotated[
        float,
        typer.Option(
            "--edge-width-mm",
            help="Width of the extended-edge lines in mm (0.2-3); wider lines suit lower "
            "resolution or more distant views (at least about 2 px in the image).",
        ),
    ] = 0.6,
    dpi: Annotated[
        int,
        typer.Option(
            "--dpi",
            help="Resolution of a .png in dots per inch (50-1200), stored in the file so "
            "printing at that resolution gives the true size. Ignored for .pdf and .svg.",
        ),
    ] = 300,
) -> None:
    """Write the dodecagon sheet to ``output``; see ``_DODECAGON_HELP`` for the user help."""
    from ..patterns import dodecagon_layout
    from ..patterns.writers import check_dpi, check_output_path, write_layout

    suffix = check_output_path(output)
    check_dpi(dpi)
    if not 0.2 <= edge_width_mm <= 3.0:
        from ..errors import InputError

        raise InputError(f"the edge width must be 0.2-3 mm, got {edge_width_mm:g}")
    layout = dodecagon_layout(
        circumradius_mm, paper.value, extended_edges=extended_edges, edge_width_mm=edge_width_mm
    )
    write_layout(layout, output, dpi=dpi)
    p = layout.parameters
    extra = " with extended edges" if extended_edges else ""
    if suffix == ".png":
        w_mm, h_mm = layout.page_size_mm
        px = f"{round(w_mm * dpi / 25.4)} x {round(h_mm * dpi / 25.4)} px"
        how = f"print at {dpi} dpi, 100 % scale ({px})"
    else:
        how = "print at 100 % scale"
    typer.echo(
        f"wrote {output}: dodecagon R = {p['circumradius_mm']:g} mm (side {p['side_mm']:.3f} mm)"
        f"{extra} on {p['paper']}, scale bar 100 mm; {how}"
    )


_PRINT_NOTE = (
    'Print at 100 % ("actual size"), no fit-to-page, and check the 100 mm scale bar with a ruler; '
    "glue the sheet flat on a rigid board."
)


def _how(layout, output: Path, dpi: int, suffix: str) -> str:
    if suffix == ".png":
        w_mm, h_mm = layout.page_size_mm
        return f"print at {dpi} dpi, 100 % scale ({round(w_mm * dpi / 25.4)} x {round(h_mm * dpi / 25.4)} px)"
    return "print at 100 % scale"


_OUTPUT = typer.Option(
    "--output", "-o", help="File to write: .pdf (recommended), .svg or .png (at --dpi).", show_default=False
)
_DPI = typer.Option("--dpi", help="Resolution of a .png (50-1200 dpi); ignored for .pdf and .svg.")


@pattern_app.command(
    "intersecting-circles",
    short_help="Two circles crossing in two points (Zhang & Li 3.3), with a 100 mm scale bar.",
)
@reports_errors
def intersecting_circles(
    output: Annotated[Path, _OUTPUT],
    radius_mm: Annotated[float, typer.Option("--radius-mm", help="Radius of the left circle, mm.")] = 50.0,
    radius2_mm: Annotated[
        float | None, typer.Option("--radius2-mm", help="Radius of the right circle, mm (default: equal).")
    ] = None,
    centre_distance_mm: Annotated[
        float,
        typer.Option(
            "--centre-distance-mm",
            help="Distance of the two centres, mm; the circles must cross: |r1 - r2| < d < r1 + r2.",
        ),
    ] = 60.0,
    style: Annotated[
        str, typer.Option("--style", help="'discs' (two filled overlapping discs) or 'outlines' (rings).")
    ] = "discs",
    stroke_mm: Annotated[float, typer.Option("--stroke-mm", help="Ring width of 'outlines', mm.")] = 2.0,
    paper: Annotated[Paper, typer.Option("--paper", help="Sheet size.", case_sensitive=False)] = Paper.a4,
    dpi: Annotated[int, _DPI] = 300,
) -> None:
    """Write the intersecting-circles target (book 3.3.1): two circles crossing in two real points.

    The circular points are the complex pair of the two ellipses' four intersections, so no
    vanishing line is needed. Calibrate with 'labtool calibrate intersecting-circles' using the
    same options. Print at 100 % ("actual size"), no fit-to-page, and check the 100 mm scale bar.
    """
    from ..patterns.circles import intersecting_circles_layout
    from ..patterns.writers import check_dpi, check_output_path, write_layout

    suffix = check_output_path(output)
    check_dpi(dpi)
    layout = intersecting_circles_layout(
        radius_mm, centre_distance_mm, paper.value, radius2_mm=radius2_mm, style=style, stroke_mm=stroke_mm
    )
    write_layout(layout, output, dpi=dpi)
    p = layout.parameters
    typer.echo(
        f"wrote {output}: intersecting circles r = {p['radius_mm']:g} / {p['radius2_mm']:g} mm, centres "
        f"{p['centre_distance_mm']:g} mm apart ({style}) on {p['paper']}, scale bar 100 mm; "
        f"{_how(layout, output, dpi, suffix)}"
    )


@pattern_app.command(
    "concentric",
    short_help="Two concentric circles (Zhang & Li 3.4), printed or as a full-screen display image.",
)
@reports_errors
def concentric(
    output: Annotated[Path, _OUTPUT],
    outer_radius_mm: Annotated[float, typer.Option("--outer-radius-mm", help="Outer radius, mm.")] = 60.0,
    ratio: Annotated[float, typer.Option("--ratio", help="Outer / inner radius (> 1.05; book: 3).")] = 3.0,
    style: Annotated[
        str, typer.Option("--style", help="'annulus' (a black ring between the radii) or 'outlines'.")
    ] = "annulus",
    stroke_mm: Annotated[float, typer.Option("--stroke-mm", help="Ring width of 'outlines', mm.")] = 2.0,
    paper: Annotated[Paper, typer.Option("--paper", help="Sheet size.", case_sensitive=False)] = Paper.a4,
    dpi: Annotated[int, _DPI] = 300,
    display: Annotated[
        str | None,
        typer.Option(
            "--display",
            help="Write a full-screen display image WxH px instead of a "
            "sheet (a .png shown at 1:1 pixels, as the book did on a monitor).",
        ),
    ] = None,
    pixel_pitch_mm: Annotated[
        float | None,
        typer.Option(
            "--pixel-pitch-mm",
            help="With --display: the screen's pixel pitch, mm "
            "(width in mm / width in px); the outer radius is then 45 % of the "
            "smaller screen side.",
        ),
    ] = None,
) -> None:
    """Write the concentric-circles target (book 3.4.1): two concentric circles, ratio --ratio.

    The imaged centre follows from the two ellipses by a small eigenproblem, the vanishing line
    from its polar. Calibrate with 'labtool calibrate concentric' using the same options. Print
    at 100 % ("actual size"), no fit-to-page, and check the 100 mm scale bar; or, with --display
    and --pixel-pitch-mm, show the PNG full screen with no scaling.
    """
    from ..errors import InputError
    from ..patterns.circles import concentric_display_image, concentric_display_layout, concentric_layout
    from ..patterns.writers import check_dpi, check_output_path, write_layout

    suffix = check_output_path(output)
    if display is not None:
        try:
            w, h = (int(v) for v in display.lower().split("x"))
        except ValueError:
            raise InputError(f"--display must be WIDTHxHEIGHT in pixels, got {display!r}") from None
        if pixel_pitch_mm is None:
            raise InputError(
                "--display needs --pixel-pitch-mm", advice="e.g. 0.2745 for a 24-inch 1920x1080 screen"
            )
        if suffix != ".png":
            raise InputError(f"a display image must be a .png, got {output.name}")
        from ..imageio import write_image_atomic

        img = concentric_display_image((w, h), pixel_pitch_mm, ratio=ratio, style=style, stroke_mm=stroke_mm)
        write_image_atomic(output, img)
        p = concentric_display_layout((w, h), pixel_pitch_mm, ratio=ratio, style=style).parameters
        typer.echo(
            f"wrote {output}: concentric circles r = {p['inner_radius_mm']:.2f} / "
            f"{p['outer_radius_mm']:.2f} mm "
            f"on a {w}x{h} px display at {pixel_pitch_mm:g} mm/px; show full screen at 1:1"
        )
        return
    check_dpi(dpi)
    layout = concentric_layout(outer_radius_mm, ratio, paper.value, style=style, stroke_mm=stroke_mm)
    write_layout(layout, output, dpi=dpi)
    p = layout.parameters
    typer.echo(
        f"wrote {output}: concentric circles r = {p['inner_radius_mm']:g} / {p['outer_radius_mm']:g} mm "
        f"({style}) on {p['paper']}, scale bar 100 mm; {_how(layout, output, dpi, suffix)}"
    )
