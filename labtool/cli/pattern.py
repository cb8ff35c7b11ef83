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
            help="Continue every side as a 0.6 mm line up to the sheet margin (book Fig. 3.18), "
            "for line-based distortion estimation.",
        ),
    ] = False,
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
    layout = dodecagon_layout(circumradius_mm, paper.value, extended_edges=extended_edges)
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
