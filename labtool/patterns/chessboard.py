"""A printable chessboard (the classic OpenCV calibration target) as a :class:`Layout`.

Used as the reference pattern when comparing labtool's dodecagon calibration with OpenCV's
``calibrateCamera``; the simulated lab renders it like any other layout.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .layout import PAPER_SIZES_MM, Layout, Text, rectangle

MIN_QUIET_ZONE_SQUARES = 1.0


def chessboard_layout(
    inner_cols: int = 9,
    inner_rows: int = 6,
    square_mm: float = 20.0,
    paper: str = "a4",
    *,
    quiet_zone_squares: float = 1.0,
) -> Layout:
    """A chessboard of ``inner_cols x inner_rows`` inner corners, centred on the sheet.

    Parameters
    ----------
    inner_cols, inner_rows: inner corners per row and per column (OpenCV's ``patternSize``
        ``(inner_cols, inner_rows)``); the board has ``(inner_cols + 1) x (inner_rows + 1)``
        squares.
    square_mm: side of one square, mm.
    paper: sheet size, a key of :data:`PAPER_SIZES_MM`. The sheet is turned to landscape when
        the board is wider than tall (``page_size_mm`` is then ``(long, short)``).
    quiet_zone_squares: the white border around the board, in squares (at least 1).

    Returns
    -------
    Layout
        ``shapes``: the black squares as anticlockwise :class:`Polygon` s in the target frame
        (mm, origin at the board's centre, x right, y up); the top-left square is white.
        ``features["corners"]``: (inner_cols * inner_rows, 2) mm, the inner corners row by row
        from the top-left, left to right within a row (x increasing), rows top to bottom
        (y decreasing): the order of ``cv2.findChessboardCornersSB`` for an upright board.
        ``features["outline"]``: (4, 2) mm, the board's outer corners, anticlockwise from the
        bottom-left.

    Notes
    -----
    ``findChessboardCornersSB`` orders the corners by the colours of the board's corner squares
    (its first corner is the one next to a white corner square, with a black one diagonally
    opposite). With a white top-left square that is the top-left inner corner. When
    ``inner_cols`` and ``inner_rows`` differ in parity (e.g. 9 x 6) the colours single out one
    corner, so the order follows the board under any rotation in the image; otherwise the
    board looks the same turned by 180 degrees and the detector's order may start at either end
    (OpenCV 5.1 starts an upright 8 x 6 board at the bottom-right); that is harmless for
    calibration, the reversed grid being the same grid turned by 180 degrees.

    Raises
    ------
    InputError
        For an unknown paper, fewer than 2 inner corners per side, a non-positive square, a quiet
        zone under one square, or a board plus quiet zone that does not fit on the sheet.
    """
    key = paper.lower()
    if key not in PAPER_SIZES_MM:
        raise InputError(f"unknown paper {paper!r}", advice=f"use one of {', '.join(PAPER_SIZES_MM)}")
    if int(inner_cols) != inner_cols or int(inner_rows) != inner_rows or inner_cols < 2 or inner_rows < 2:
        raise InputError(
            f"a chessboard needs at least 2 x 2 inner corners, got {inner_cols} x {inner_rows}"
        )
    inner_cols, inner_rows = int(inner_cols), int(inner_rows)
    if not square_mm > 0:
        raise InputError(f"the square size must be positive, got {square_mm} mm")
    if not quiet_zone_squares >= MIN_QUIET_ZONE_SQUARES:
        raise InputError(
            f"the quiet zone must be at least {MIN_QUIET_ZONE_SQUARES:g} square wide, "
            f"got {quiet_zone_squares:g}"
        )
    n_cols, n_rows = inner_cols + 1, inner_rows + 1  # squares
    bw, bh = n_cols * square_mm, n_rows * square_mm
    short, long_ = sorted(PAPER_SIZES_MM[key])
    W, H = (long_, short) if bw > bh else (short, long_)
    quiet = quiet_zone_squares * square_mm
    need_w, need_h = bw + 2 * quiet, bh + 2 * quiet
    if need_w > W or need_h > H:
        fit = min(W / (n_cols + 2 * quiet_zone_squares), H / (n_rows + 2 * quiet_zone_squares))
        raise InputError(
            f"a {inner_cols} x {inner_rows} chessboard of {square_mm:g} mm squares with its quiet zone "
            f"({need_w:g} x {need_h:g} mm) does not fit on {key} ({W:g} x {H:g} mm)",
            advice=f"use squares of at most {np.floor(fit * 10) / 10:g} mm on {key}, or larger paper",
        )
    x0, y1 = -bw / 2, bh / 2  # top-left of the board
    shapes = tuple(
        rectangle(
            x0 + i * square_mm, y1 - (j + 1) * square_mm, x0 + (i + 1) * square_mm, y1 - j * square_mm
        )
        for j in range(n_rows)
        for i in range(n_cols)
        if (i + j) % 2 == 1  # white top-left square
    )
    cx = x0 + square_mm * np.arange(1, inner_cols + 1)
    cy = y1 - square_mm * np.arange(1, inner_rows + 1)
    corners = np.column_stack([np.tile(cx, inner_rows), np.repeat(cy, inner_cols)])
    outline = np.array([[-bw / 2, -bh / 2], [bw / 2, -bh / 2], [bw / 2, bh / 2], [-bw / 2, bh / 2]])
    params = {
        "pattern": "chessboard",
        "inner_cols": inner_cols,
        "inner_rows": inner_rows,
        "square_mm": float(square_mm),
        "quiet_zone_squares": float(quiet_zone_squares),
        "paper": key,
    }
    texts: tuple[Text, ...] = ()
    band = (H - need_h) / 2  # free paper below the quiet zone
    if band >= 8.0:
        texts = (
            Text(
                (-bw / 2, -H / 2 + band / 2 - 1.5),
                f"labtool chessboard  {inner_cols} x {inner_rows} inner corners  square {square_mm:g} mm  "
                f"paper {key}  print at 100 %",
                3.0,
            ),
        )
    return Layout(
        name="chessboard",
        page_size_mm=(W, H),
        page_origin_mm=(W / 2, H / 2),
        shapes=shapes,
        texts=texts,
        parameters=params,
        features={"corners": corners, "outline": outline},
    )
