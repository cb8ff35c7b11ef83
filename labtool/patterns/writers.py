"""Write a :class:`Layout` to a printable file, dispatching on the file suffix.

Supported formats, all at exact physical scale (1 layout mm is 1 printed mm when the file is
printed at 100 %, with no fit-to-page):

``.pdf``
    Vector, page size ``layout.page_size_mm`` (1 mm = 72/25.4 pt); see :mod:`.pdf`.
``.svg``
    Vector, ``width``/``height`` in mm and a mm ``viewBox`` (1 user unit = 1 mm); see :mod:`.svg`.
``.png``
    Anti-aliased greyscale raster at ``dpi`` with the dpi in the pHYs chunk; see :mod:`.png`.

The backends import their heavy dependencies (reportlab, cv2) only when they are used.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import InputError
from .layout import Layout

SUPPORTED_SUFFIXES: tuple[str, ...] = (".pdf", ".svg", ".png")
DPI_RANGE: tuple[int, int] = (50, 1200)
MM_PER_INCH = 25.4
PT_PER_MM = 72.0 / MM_PER_INCH
GENERATOR = f"labtool {__version__}"


def check_output_path(path: Path) -> str:
    """Check that ``path`` has a supported suffix and an existing folder; return the suffix.

    Raises
    ------
    InputError
        For an unknown suffix (the advice lists the supported ones) or a missing folder.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(
            f"cannot write a pattern to {str(path)!r}: unknown file type {suffix or '(none)'!r}",
            advice=f"use one of {', '.join(SUPPORTED_SUFFIXES)}",
        )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise InputError(f"cannot write {str(path)!r}: folder {str(parent)!r} does not exist")
    return suffix


def check_dpi(dpi: int) -> int:
    """Return ``dpi`` (dots per inch) if it lies in :data:`DPI_RANGE`, else raise InputError."""
    lo, hi = DPI_RANGE
    if not isinstance(dpi, int | np.integer) or not lo <= int(dpi) <= hi:
        raise InputError(f"dpi must be a whole number from {lo} to {hi}, got {dpi!r}")
    return int(dpi)


def write_layout(layout: Layout, path: Path, *, dpi: int = 300) -> Path:
    """Write ``layout`` to ``path`` as PDF, SVG or PNG, chosen by the suffix of ``path``.

    Parameters
    ----------
    layout:
        The sheet to write; shapes in the target frame, mm.
    path:
        Output file ending in ``.pdf``, ``.svg`` or ``.png`` (case-insensitive). Its folder must
        exist; an existing file is overwritten.
    dpi:
        Raster resolution in dots per inch, used for ``.png`` only (checked for every format).

    Returns
    -------
    Path
        ``path``, as written.

    Raises
    ------
    InputError
        Unknown suffix, dpi out of range, or a path that cannot be written (named in the message).
    """
    path = Path(path)
    suffix = check_output_path(path)
    dpi = check_dpi(dpi)
    data: bytes
    if suffix == ".pdf":
        from .pdf import render_pdf

        data = render_pdf(layout)
    elif suffix == ".svg":
        from .svg import render_svg

        data = render_svg(layout).encode("utf-8")
    else:
        from .png import render_png

        data = render_png(layout, dpi=dpi)
    try:
        path.write_bytes(data)
    except OSError as err:
        raise InputError(
            f"cannot write {str(path)!r}: {err.strerror or err}",
            advice="choose a writable file path",
        ) from None
    return path


# ---------------------------------------------------------------------------------------------
# Helpers shared by the backends.


def target_to_page(layout: Layout, points: np.ndarray) -> np.ndarray:
    """Map target-frame points (N, 2) mm to page coordinates (N, 2) mm.

    Page coordinates have their origin at the sheet's bottom-left corner, x right, y up:
    ``page = target + layout.page_origin_mm``.
    """
    return np.asarray(points, float).reshape(-1, 2) + np.asarray(layout.page_origin_mm, float)


def parameters_json(layout: Layout) -> str:
    """``layout.parameters`` plus the pattern name and generator, as one line of JSON."""
    record = {"name": layout.name, **layout.parameters, "generator": GENERATOR}
    return json.dumps(record, sort_keys=False, default=str)


def parameters_keywords(layout: Layout) -> list[str]:
    """``layout.parameters`` as ``key=value`` strings (floats with up to 6 decimals)."""
    out = []
    for key, value in layout.parameters.items():
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        out.append(f"{key}={text}")
    return out


def title(layout: Layout) -> str:
    """A document title, e.g. ``"labtool dodecagon pattern"``."""
    return f"labtool {layout.name} pattern"
