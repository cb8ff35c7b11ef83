"""Pattern writers: the written PDF, SVG and PNG files are measured and held to 0.1 mm.

Each format is read back independently of the writer (XML for SVG, the uncompressed content
stream for PDF, pixels and the pHYs chunk for PNG), converted to the target frame (mm) and compared
with the book geometry (:func:`regular_polygon_vertices`, a 100 mm scale bar).
"""

from __future__ import annotations

import json
import re
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest

from labtool.errors import InputError
from labtool.patterns import Disc, Layout, dodecagon_layout, regular_polygon_vertices
from labtool.patterns.writers import write_layout

# Tolerances, in one place (mm).
TOL_MM = 0.1  # geometry of every format
TOL_COLLINEAR_MM = 0.05  # extended edges against the dodecagon's sides
PT_PER_MM = 72.0 / 25.4
R_MM = 80.0
SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("patterns")


@pytest.fixture(scope="module")
def plain() -> Layout:
    return dodecagon_layout(R_MM, "a4")


@pytest.fixture(scope="module")
def extended() -> Layout:
    return dodecagon_layout(R_MM, "a4", extended_edges=True)


# ---------------------------------------------------------------------------------------------
# Readers: file -> filled shapes as vertex arrays in the target frame (mm).


def svg_polygons(path: Path, layout: Layout) -> list[np.ndarray]:
    root = ET.parse(path).getroot()
    ink = root.find(f"{SVG}g[@id='ink']")
    H = float(root.get("viewBox").split()[3])
    ox, oy = layout.page_origin_mm
    out = []
    for poly in ink.findall(f"{SVG}polygon"):
        xy = np.array([[float(v) for v in p.split(",")] for p in poly.get("points").split()])
        out.append(np.c_[xy[:, 0] - ox, (H - xy[:, 1]) - oy])
    return out


def pdf_content(path: Path) -> str:
    data = path.read_bytes()
    streams = re.findall(rb"stream\r?\n(.*?)endstream", data, re.S)
    pages = [s for s in streams if b" m " in s]
    assert len(pages) == 1, "expected one uncompressed page content stream"
    return pages[0].decode("latin-1")


def pdf_filled_paths(path: Path, layout: Layout) -> list[list[np.ndarray]]:
    """Filled paths, each a list of subpaths (N, 2) target mm; curve control points included."""
    content = re.sub(r"BT.*?ET", " ", pdf_content(path), flags=re.S)
    for m in re.finditer(r"((?:-?[\d.]+\s+){6})cm", content):
        assert [float(v) for v in m.group(1).split()] == [1, 0, 0, 1, 0, 0], "non-identity cm"
    origin = np.asarray(layout.page_origin_mm)
    paths, subpaths, current, stack = [], [], [], []
    for tok in content.split():
        if re.fullmatch(r"-?\d*\.?\d+", tok):
            stack.append(float(tok))
            continue
        if tok == "m":
            if current:
                subpaths.append(current)
            current = [stack[-2:]]
        elif tok == "l":
            current.append(stack[-2:])
        elif tok == "c":
            current += [stack[-6:-4], stack[-4:-2], stack[-2:]]
        elif tok in ("f", "f*"):
            subpaths.append(current)
            paths.append([np.asarray(s) / PT_PER_MM - origin for s in subpaths])
            subpaths, current = [], []
        elif tok == "n":
            subpaths, current = [], []
        stack = []
    return paths


def pdf_polygons(path: Path, layout: Layout) -> list[np.ndarray]:
    return [p[0] for p in pdf_filled_paths(path, layout)]


READERS = {"svg": svg_polygons, "pdf": pdf_polygons}


def png_read(path: Path) -> tuple[np.ndarray, float]:
    """Darkness image in [0, 1] (1 = black) and the dpi from the pHYs chunk."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, dpi = 8, None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        if kind == b"pHYs":
            ppx, ppy, unit = struct.unpack(">IIB", data[pos + 8 : pos + 17])
            assert unit == 1 and ppx == ppy
            dpi = ppx * 0.0254
        pos += 12 + n
    assert dpi is not None, "no pHYs chunk"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None and img.dtype == np.uint8 and img.ndim == 2
    return 1.0 - img.astype(float) / 255.0, dpi


def to_pixels(layout: Layout, pts: np.ndarray, dpi: float) -> np.ndarray:
    """Target mm -> pixel coordinates (centres at integers), image top-left at the sheet's."""
    s = dpi / 25.4
    page = np.asarray(pts, float) + layout.page_origin_mm
    return np.c_[page[:, 0] * s - 0.5, (layout.page_size_mm[1] - page[:, 1]) * s - 0.5]


def sample(dark: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``dark`` at pixel coordinates ``uv`` (N, 2)."""
    u, v = uv[:, 0].astype(np.float32), uv[:, 1].astype(np.float32)
    return cv2.remap(dark.astype(np.float32), u[None], v[None], cv2.INTER_LINEAR)[0]


def dodecagon_polygon(polys: list[np.ndarray]) -> np.ndarray:
    (dodeca,) = [p for p in polys if len(p) == 12]
    return dodeca


def scale_bar(polys: list[np.ndarray]) -> np.ndarray:
    (bar,) = [p for p in polys if len(p) == 4 and np.ptp(p[:, 1]) < 2.0 and np.ptp(p[:, 0]) > 50]
    return bar


# ---------------------------------------------------------------------------------------------
# Vector formats.


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_vector_dodecagon_and_scale_bar(fmt, plain, out):
    path = write_layout(plain, out / f"plain.{fmt}")
    polys = READERS[fmt](path, plain)
    assert len(polys) == len(plain.shapes)
    err = np.linalg.norm(dodecagon_polygon(polys) - regular_polygon_vertices(R_MM), axis=1)
    assert err.max() < TOL_MM
    bar = scale_bar(polys)
    assert abs(np.ptp(bar[:, 0]) - 100.0) < TOL_MM
    assert abs(bar[:, 0].min() - (-50.0)) < TOL_MM  # centred under the dodecagon
    for poly, shape in zip(polys, plain.shapes, strict=True):  # every shape, vertex by vertex
        assert np.abs(poly - shape.vertices).max() < TOL_MM


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_vector_extended_edges_are_collinear_with_sides(fmt, extended, out):
    path = write_layout(extended, out / f"extended.{fmt}")
    polys = READERS[fmt](path, extended)
    V = regular_polygon_vertices(R_MM)
    side = np.linalg.norm(V[1] - V[0])
    long_thin = [  # not the 1 mm high scale bar
        len(p) == 4 and np.linalg.norm(p[1] - p[0]) > 2 * side and np.linalg.norm(p[3] - p[0]) < 0.9
        for p in polys
    ]
    strokes = [p for p, keep in zip(polys, long_thin, strict=True) if keep]
    assert len(strokes) == 12
    matched = set()
    for st in strokes:
        assert abs(np.linalg.norm(st[3] - st[0]) - 0.6) < TOL_COLLINEAR_MM  # stroke width
        P, Q = (st[0] + st[3]) / 2, (st[1] + st[2]) / 2  # centreline ends
        for k in range(12):
            a, b = V[k], V[(k + 1) % 12]
            d = (b - a) / np.linalg.norm(b - a)
            n = np.array([-d[1], d[0]])
            if max(abs(n @ (P - a)), abs(n @ (Q - a))) < TOL_COLLINEAR_MM:
                lo, hi = sorted((d @ (P - a), d @ (Q - a)))
                assert lo < -1.0 and hi > side + 1.0  # runs past both vertices
                matched.add(k)
    assert matched == set(range(12))


@pytest.mark.parametrize(("paper", "size_pt"), [("a4", (595.2756, 841.8898)), ("letter", (612, 792))])
def test_pdf_page_size_and_metadata(paper, size_pt, out):
    layout = dodecagon_layout(R_MM, paper)
    data = write_layout(layout, out / f"page_{paper}.pdf").read_bytes()
    (box,) = re.findall(rb"/MediaBox \[ ([^\]]+) \]", data)
    assert np.allclose([float(v) for v in box.split()], [0, 0, *size_pt], atol=0.01)
    assert b"/Title (labtool dodecagon pattern)" in data
    keywords = re.search(rb"/Keywords \(([^)]*)\)", data).group(1).decode()
    assert f"circumradius_mm=80, side_mm=41.411, paper={paper}" in keywords
    assert b'"circumradius_mm": 80.0' in re.search(rb"/Subject \((.*?)\) /", data).group(1)


def test_svg_page_size_and_metadata(plain, out):
    root = ET.parse(write_layout(plain, out / "meta.svg")).getroot()
    assert (root.get("width"), root.get("height")) == ("210mm", "297mm")
    assert root.get("viewBox") == "0 0 210 297"
    params = json.loads(root.find(f"{SVG}metadata").text)
    assert params | plain.parameters == params  # every parameter recorded, unchanged
    assert "circumradius_mm=80" in root.find(f"{SVG}desc").text


def disc_layout() -> Layout:
    shapes = (Disc((0.0, 0.0), 10.0), Disc((30.0, 5.0), 12.0, 7.0))
    return Layout("discs", (100.0, 80.0), (40.0, 30.0), shapes)


def test_svg_and_pdf_discs(out):
    layout = disc_layout()
    root = ET.parse(write_layout(layout, out / "discs.svg")).getroot()
    disc, ring = root.find(f"{SVG}g[@id='ink']").findall(f"{SVG}circle")
    assert [float(disc.get(k)) for k in ("cx", "cy", "r")] == pytest.approx([40, 50, 10], abs=1e-6)
    r_mid, w = float(ring.get("r")), float(ring.get("stroke-width"))
    assert (r_mid - w / 2, r_mid + w / 2) == pytest.approx((7.0, 12.0), abs=1e-6)
    assert ring.get("fill") == "none"
    assert (float(ring.get("cx")), float(ring.get("cy"))) == pytest.approx((70, 45), abs=1e-6)
    paths = pdf_filled_paths(write_layout(layout, out / "discs.pdf"), layout)
    assert [len(p) for p in paths] == [1, 2]  # a ring is outer + inner subpath
    for (cx, cy), radii, subpaths in (((0, 0), (10,), paths[0]), ((30, 5), (12, 7), paths[1])):
        for r, pts in zip(radii, subpaths, strict=True):
            on = pts[::3]  # on-curve points; evaluate each cubic at its middle as well
            c0, c1, end = pts[1::3], pts[2::3], pts[3::3]
            mid = (on[:-1] + 3 * c0 + 3 * c1 + end) / 8
            rad = np.linalg.norm(np.r_[on, mid] - (cx, cy), axis=1)
            assert np.abs(rad - r).max() < TOL_MM / 100


# ---------------------------------------------------------------------------------------------
# PNG: measured from the pixels.


def edge_points(dark, layout, dpi, k, R):
    """Sub-pixel points (mm, target frame) on side ``k`` (outward normal at 30 k deg)."""
    theta = np.deg2rad(30.0 * k)
    n, d = np.array([np.cos(theta), np.sin(theta)]), np.array([-np.sin(theta), np.cos(theta)])
    apothem, side = R * np.cos(np.pi / 12), 2 * R * np.sin(np.pi / 12)
    offs = np.arange(-2.0, 2.0, 0.01)
    pts = []
    for t in np.linspace(-0.35, 0.35, 15) * side:
        line = (apothem + offs)[:, None] * n + t * d
        prof = sample(dark, to_pixels(layout, line, dpi))
        i = int(np.argmax(prof < 0.5))  # first sample outside the ink
        assert i > 0 and prof[0] > 0.95 and prof[-1] < 0.05
        s = offs[i - 1] + (prof[i - 1] - 0.5) / (prof[i - 1] - prof[i]) * (offs[i] - offs[i - 1])
        pts.append((apothem + s) * n + t * d)
    return np.array(pts)


def fit_line(pts):
    c = pts.mean(axis=0)
    normal = np.linalg.svd(pts - c)[2][1]
    return np.r_[normal, -normal @ c]


@pytest.fixture(scope="module", params=[150, 300])
def png_plain(request, plain, out):
    dark, dpi = png_read(write_layout(plain, out / f"plain_{request.param}.png", dpi=request.param))
    return dark, dpi, request.param


def test_png_size_and_dpi(png_plain):
    dark, dpi, nominal = png_plain
    # pHYs stores whole pixels per metre: the nearest to the nominal dpi.
    assert abs(dpi - nominal) <= 0.5 * 0.0254 + 1e-9
    assert dark.shape == (round(297 * nominal / 25.4), round(210 * nominal / 25.4))
    # Printed at the stored resolution, the image is the sheet's size to well under a pixel.
    size_mm = np.array(dark.shape[::-1]) / dpi * 25.4
    assert np.abs(size_mm - (210, 297)).max() < 25.4 / nominal


def test_png_dodecagon_vertices_flats_and_corners(png_plain, plain):
    dark, dpi, _ = png_plain
    lines = [fit_line(edge_points(dark, plain, dpi, k, R_MM)) for k in range(12)]
    V = np.array([np.cross(lines[k], lines[(k + 1) % 12]) for k in range(12)])  # vertex k
    V = V[:, :2] / V[:, 2:]
    assert np.linalg.norm(V - regular_polygon_vertices(R_MM), axis=1).max() < TOL_MM
    corners = np.linalg.norm(V[:6] - V[6:], axis=1)
    assert np.abs(corners - 2 * R_MM).max() < TOL_MM
    # Across the flats from the summed darkness along rows/columns through the centre.
    s = dpi / 25.4
    uc, vc = to_pixels(plain, np.zeros((1, 2)), dpi)[0]
    half = int((R_MM + 5) * s)
    cols = np.arange(round(uc - 10 * s), round(uc + 10 * s))
    rows = np.arange(round(vc - 10 * s), round(vc + 10 * s))
    flats_v = dark[round(vc) - half : round(vc) + half, cols].sum(axis=0) / s
    flats_h = dark[rows, round(uc) - half : round(uc) + half].sum(axis=1) / s
    flats = 2 * R_MM * np.cos(np.pi / 12)
    assert np.abs(flats_v - flats).max() < TOL_MM
    assert np.abs(flats_h - flats).max() < TOL_MM
    # And R from the area (3 R^2 for a regular dodecagon).
    area = dark[round(vc) - half : round(vc) + half, round(uc) - half : round(uc) + half].sum()
    assert abs(np.sqrt(area / s**2 / 3) - R_MM) < TOL_MM


def test_png_scale_bar_is_100_mm(png_plain, plain):
    dark, dpi, _ = png_plain
    s = dpi / 25.4
    (x0, y_bar), _ = plain.features["scale_bar"]
    _, v = to_pixels(plain, np.array([[0.0, y_bar + 0.5]]), dpi)[0]  # mid-height of the 1 mm bar
    rows = dark[round(v) - 1 : round(v) + 2]  # inside the bar at 150 dpi too
    assert np.abs(rows.sum(axis=1) / s - 100.0).max() < TOL_MM  # integrated darkness
    prof = rows.mean(axis=0)
    ink = np.flatnonzero(prof >= 0.5)
    left = ink[0] - 1 + (0.5 - prof[ink[0] - 1]) / (prof[ink[0]] - prof[ink[0] - 1])
    right = ink[-1] + (prof[ink[-1]] - 0.5) / (prof[ink[-1]] - prof[ink[-1] + 1])
    assert abs((right - left) / s - 100.0) < TOL_MM  # threshold crossings
    assert abs((left + 0.5) / s - plain.page_origin_mm[0] - x0) < TOL_MM


def test_png_extended_edges(extended, plain, out):
    dark, dpi = png_read(write_layout(extended, out / "extended.png"))
    dark_plain, _ = png_read(write_layout(plain, out / "plain_check.png"))
    V = regular_polygon_vertices(R_MM)
    for k in range(12):
        a, b = V[k], V[(k + 1) % 12]
        d = (b - a) / np.linalg.norm(b - a)
        n = np.array([-d[1], d[0]])
        on = np.array([a - 5 * d, b + 5 * d, b + 15 * d])  # on the side's line, past the vertices
        off = np.r_[on + n, on - n]  # 1 mm either side; the stroke is 0.6 mm wide
        assert sample(dark, to_pixels(extended, on, dpi)).min() > 0.95
        assert sample(dark, to_pixels(extended, off, dpi)).max() < 0.05
        assert sample(dark_plain, to_pixels(plain, on, dpi)).max() < 0.05


def test_png_discs_area_and_centre(out):
    layout = disc_layout()
    dark, dpi = png_read(write_layout(layout, out / "discs.png", dpi=300))
    s = dpi / 25.4
    uv = to_pixels(layout, np.array([[0.0, 0.0], [30.0, 5.0]]), dpi)
    for (u, v), (r, ri) in zip(uv, ((10.0, 0.0), (12.0, 7.0)), strict=True):
        h = int(14 * s)
        r0, c0 = round(v) - h, round(u) - h
        win = dark[r0 : r0 + 2 * h, c0 : c0 + 2 * h]
        assert abs(win.sum() / s**2 - np.pi * (r**2 - ri**2)) < 2 * np.pi * r * TOL_MM / 10
        yy, xx = np.mgrid[r0 : r0 + 2 * h, c0 : c0 + 2 * h]
        cu, cv = (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()
        assert np.hypot(cu - u, cv - v) / s < TOL_MM
        assert dark[round(v), round(u)] == pytest.approx(0.0 if ri else 1.0)


# ---------------------------------------------------------------------------------------------
# Errors.


def test_unknown_suffix_lists_supported(plain, out):
    with pytest.raises(InputError, match=r"\.pdf, \.svg, \.png") as info:
        write_layout(plain, out / "pattern.jpg")
    assert "pattern.jpg" in str(info.value)
    assert not (out / "pattern.jpg").exists()


def test_unwritable_path_is_named(plain, out):
    target = out / "no_such_folder" / "pattern.pdf"
    with pytest.raises(InputError, match="no_such_folder"):
        write_layout(plain, target)
    (out / "a_folder.svg").mkdir()
    with pytest.raises(InputError, match=r"a_folder\.svg"):
        write_layout(plain, out / "a_folder.svg")


def test_dpi_out_of_range(plain, out):
    with pytest.raises(InputError, match="dpi"):
        write_layout(plain, out / "x.png", dpi=10)
