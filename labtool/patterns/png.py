"""PNG backend: a :class:`Layout` rasterised at a given dpi with exact area coverage.

Raster geometry
---------------
The image is ``round(W * dpi / 25.4)`` by ``round(H * dpi / 25.4)`` px for a ``W x H`` mm sheet,
with its top-left corner at the sheet's top-left corner. A page point ``(x, y)`` mm (from the
bottom-left, y up) lies at pixel coordinates (``docs/conventions.md``: pixel centres at integers)

    u = x * dpi / 25.4 - 0.5,    v = (H - y) * dpi / 25.4 - 0.5.

Anti-aliasing is exact: each pixel's grey level is ``255 * (1 - a)``, where ``a`` is the fraction of
the pixel's area covered by the shape (signed-area accumulation, as in font rasterisers; overlapping
shapes combine by the per-pixel maximum). Discs are polygons with enough sides for a sagitta below
0.01 px and the same area as the disc. Margin text is drawn with ``cv2.putText`` (OpenCV font,
approximate size); it is annotation, not geometry.

The file is 8-bit greyscale, written with zlib, and stores the resolution in the pHYs chunk so that
printing "at the file's resolution" gives the physical size, plus the parameters as tEXt chunks.
pHYs holds whole pixels per metre, ``round(dpi / 0.0254)``, so the stored resolution is the nominal
dpi to within 0.5 px/m (relative 1.7e-6 at 300 dpi; 8.3e-5 at 150 dpi, 0.025 mm over 297 mm).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np

from .layout import Disc, Layout, Polygon
from .writers import GENERATOR, MM_PER_INCH, parameters_json, target_to_page, title

_BAND_ROWS = 512  # rows per dense accumulation band (bounds memory for long diagonal strokes)
_SAGITTA_PX = 0.01  # max distance between a disc and its polygon


def render_png(layout: Layout, *, dpi: int = 300) -> bytes:
    """Render ``layout`` to the bytes of a greyscale PNG at ``dpi`` (pHYs chunk set)."""
    image = rasterise_layout(layout, dpi=dpi)
    texts = {
        "Title": title(layout),
        "Description": parameters_json(layout),
        "Software": GENERATOR,
        "Comment": f"print at {dpi} dpi, 100 % scale (no fit-to-page)",
    }
    return encode_png(image, dpi=dpi, texts=texts)


def rasterise_layout(layout: Layout, *, dpi: int = 300, with_text: bool = True) -> np.ndarray:
    """Rasterise ``layout`` to a greyscale image, ink black (0) on white (255).

    Parameters
    ----------
    layout:
        The sheet; shapes in the target frame, mm.
    dpi:
        Resolution in dots (pixels) per inch; ``dpi / 25.4`` px per mm.
    with_text:
        Draw the margin texts (cv2.putText, approximate size) on top.

    Returns
    -------
    np.ndarray
        ``uint8`` array (H_px, W_px); see the module docstring for the pixel geometry.
    """
    s = dpi / MM_PER_INCH
    w_mm, h_mm = layout.page_size_mm
    ink = np.zeros((round(h_mm * s), round(w_mm * s)), np.uint8)
    for shape in layout.shapes:
        _fill(ink, [_to_raster(layout, c, s) for c in _contours(shape, s)])
    image = 255 - ink
    if with_text:
        _draw_texts(image, layout, s)
    return image


def encode_png(image: np.ndarray, *, dpi: float, texts: dict[str, str] | None = None) -> bytes:
    """Encode a ``uint8`` (H, W) greyscale image as PNG with a pHYs chunk for ``dpi``.

    ``texts`` become tEXt chunks (keyword -> Latin-1 text).
    """
    image = np.ascontiguousarray(image, np.uint8)
    h, w = image.shape
    raw = np.zeros((h, w + 1), np.uint8)  # filter byte 0 (None) per row
    raw[:, 1:] = image
    ppm = round(dpi / (MM_PER_INCH / 1000.0))  # pixels per metre
    chunks = [
        _chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)),
        _chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1)),
    ]
    for key, value in (texts or {}).items():
        text = key.encode("latin-1") + b"\0" + value.encode("latin-1", "replace")
        chunks.append(_chunk(b"tEXt", text))
    chunks.append(_chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)))
    chunks.append(_chunk(b"IEND", b""))
    return b"\x89PNG\r\n\x1a\n" + b"".join(chunks)


def _chunk(kind: bytes, data: bytes) -> bytes:
    crc = zlib.crc32(kind + data) & 0xFFFFFFFF
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", crc)


def _contours(shape: Polygon | Disc, s: float) -> list[np.ndarray]:
    """Closed contours (N, 2) in the target frame, mm; a ring's inner contour runs clockwise."""
    if isinstance(shape, Polygon):
        return [np.asarray(shape.vertices, float)]
    if isinstance(shape, Disc):
        out = [_disc_polygon(shape.centre, shape.radius, s)]
        if shape.inner_radius > 0:
            out.append(_disc_polygon(shape.centre, shape.inner_radius, s)[::-1])
        return out
    raise TypeError(f"unknown shape {type(shape).__name__}")  # pragma: no cover


def _disc_polygon(centre: tuple[float, float], radius: float, s: float) -> np.ndarray:
    """Anticlockwise regular polygon with the disc's area and a sagitta below 0.01 px."""
    n = max(64, int(np.ceil(np.pi * np.sqrt(radius * s / (2 * _SAGITTA_PX)))))
    r = radius * np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))  # equal-area polygon
    a = 2 * np.pi * np.arange(n) / n
    return np.c_[centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)]


def _to_raster(layout: Layout, points: np.ndarray, s: float) -> np.ndarray:
    """Target mm (N, 2) to raster corner coordinates (N, 2), px.

    Pixel ``(row r, col c)`` covers ``[c, c+1] x [r, r+1]``; add -0.5 for the OpenCV convention.
    """
    page = target_to_page(layout, points)
    return np.c_[page[:, 0] * s, (layout.page_size_mm[1] - page[:, 1]) * s]


def _fill(ink: np.ndarray, contours: list[np.ndarray]) -> None:
    """Max-combine the exact area coverage of closed ``contours`` (nonzero winding) into ``ink``.

    ``contours`` are (N, 2) arrays in raster corner coordinates (px); ``ink`` is uint8 darkness
    (255 = fully covered), modified in place.
    """
    rows, cols, vals = [], [], []
    for pts in contours:
        for p, q in zip(pts, np.roll(pts, -1, axis=0), strict=True):
            r, c, v = _edge_cells(p, q)
            rows.append(r)
            cols.append(c)
            vals.append(v)
    if not rows:
        return
    row, col, val = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    keep = (row >= 0) & (row < ink.shape[0])
    row, col, val = row[keep], col[keep], val[keep]
    if row.size == 0:
        return
    c0 = int(col.min())
    ncols = int(col.max()) - c0 + 1
    x_lo, x_hi = max(c0, 0), min(c0 + ncols, ink.shape[1])  # image columns covered
    if x_hi <= x_lo:
        return
    order = np.argsort(row, kind="stable")
    row, col, val = row[order], col[order] - c0, val[order]
    for r0 in range(int(row[0]), int(row[-1]) + 1, _BAND_ROWS):
        i, j = np.searchsorted(row, [r0, r0 + _BAND_ROWS])
        if i == j:
            continue
        nrows = int(row[j - 1]) - r0 + 1
        flat = (row[i:j] - r0) * ncols + col[i:j]
        acc = np.bincount(flat, weights=val[i:j], minlength=nrows * ncols)
        cover = np.abs(np.cumsum(acc.reshape(nrows, ncols), axis=1))[:, x_lo - c0 : x_hi - c0]
        level = np.rint(np.clip(cover, 0.0, 1.0) * 255).astype(np.uint8)
        band = ink[r0 : r0 + nrows, x_lo:x_hi]
        np.maximum(band, level, out=band)


def _edge_cells(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accumulation entries ``(row, col, value)`` of the directed edge ``p -> q`` (raster coords).

    The edge is cut where it crosses pixel boundaries; each piece with signed height ``d`` and mean
    x-offset ``f`` in its cell adds ``d (1 - f)`` to its cell and ``d f`` to the next cell to the
    right, so a running sum along each row gives the signed covered area of every pixel.
    """
    (x0, y0), (x1, y1) = p, q
    if y0 == y1:
        return (np.empty(0, np.int64),) * 2 + (np.empty(0),)
    ts = [np.array([0.0, 1.0])]
    for a, b in ((x0, x1), (y0, y1)):
        if a != b:
            k = np.arange(np.ceil(min(a, b)), np.floor(max(a, b)) + 1)
            ts.append((k - a) / (b - a))
    t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
    x = x0 + t * (x1 - x0)
    y = y0 + t * (y1 - y0)
    xm, ym = (x[:-1] + x[1:]) / 2, (y[:-1] + y[1:]) / 2
    d = np.diff(y)
    col = np.floor(xm).astype(np.int64)
    row = np.floor(ym).astype(np.int64)
    f = xm - col
    return np.r_[row, row], np.r_[col, col + 1], np.r_[d * (1 - f), d * f]


def _draw_texts(image: np.ndarray, layout: Layout, s: float) -> None:
    """Draw ``layout.texts`` in black, baseline-left at each position, about ``size_mm`` high."""
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    (_, cap_px_at_1), _ = cv2.getTextSize("H", font, 1.0, 1)
    for text in layout.texts:
        x, y = _to_raster(layout, np.asarray(text.position), s)[0] - 0.5
        cap_px = 0.72 * text.size_mm * s  # Helvetica's cap height is about 0.72 em
        thickness = max(1, round(0.08 * text.size_mm * s))
        cv2.putText(
            image,
            text.text,
            (round(x), round(y)),
            font,
            cap_px / cap_px_at_1,
            0,
            thickness,
            cv2.LINE_AA,
        )
