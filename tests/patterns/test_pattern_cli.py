"""``labtool pattern dodecagon``: files written, one success line, one-line errors with exit 2."""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from typer.testing import CliRunner

from labtool.cli import app
from labtool.patterns import dodecagon_layout, regular_polygon_vertices

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, ["pattern", "dodecagon", *args])


def one_error_line(result) -> str:
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("labtool: error: ")
    return lines[0]


def test_pdf_default_is_80_mm_on_a4(tmp_path):
    out = tmp_path / "pattern.pdf"
    result = run("-o", str(out))
    assert result.exit_code == 0, result.stderr
    assert out.read_bytes().startswith(b"%PDF")
    assert b"/MediaBox [ 0 0 595.2756 841.8898 ]" in out.read_bytes()
    (line,) = result.stdout.strip().splitlines()
    assert line == (
        f"wrote {out}: dodecagon R = 80 mm (side 41.411 mm) on a4, scale bar 100 mm; print at 100 % scale"
    )


def test_svg_with_radius_is_measured(tmp_path):
    out = tmp_path / "small.svg"
    result = run("--circumradius-mm", "50", "--paper", "LETTER", "-o", str(out))
    assert result.exit_code == 0, result.stderr
    assert "R = 50 mm (side 25.882 mm)" in result.stdout and "on letter" in result.stdout
    root = ET.parse(out).getroot()
    assert (root.get("width"), root.get("height")) == ("215.9mm", "279.4mm")
    poly = root.find("{http://www.w3.org/2000/svg}g[@id='ink']/{http://www.w3.org/2000/svg}polygon")
    xy = np.array([[float(v) for v in p.split(",")] for p in poly.get("points").split()])
    ox, oy = dodecagon_layout(50.0, "letter").page_origin_mm
    V = np.c_[xy[:, 0] - ox, 279.4 - xy[:, 1] - oy]
    assert np.linalg.norm(V - regular_polygon_vertices(50.0), axis=1).max() < 0.1


def test_png_extended_edges_at_dpi(tmp_path):
    out = tmp_path / "ext.png"
    result = run("--extended-edges", "--dpi", "100", "--paper", "a3", "-o", str(out))
    assert result.exit_code == 0, result.stderr
    assert "with extended edges on a3" in result.stdout
    assert "print at 100 dpi, 100 % scale (1169 x 1654 px)" in result.stdout
    data = out.read_bytes()
    w, h = struct.unpack(">II", data[16:24])
    assert (w, h) == (round(297 / 25.4 * 100), round(420 / 25.4 * 100))
    i = data.index(b"pHYs")
    ppm, _, unit = struct.unpack(">IIB", data[i + 4 : i + 13])
    assert unit == 1 and ppm == round(100 / 0.0254)


def test_bad_suffix_is_one_line_exit_2(tmp_path):
    out = tmp_path / "pattern.jpg"
    result = run("-o", str(out))
    assert result.exit_code == 2
    line = one_error_line(result)
    assert "pattern.jpg" in line and ".pdf, .svg, .png" in line
    assert not out.exists()


@pytest.mark.parametrize(("radius", "paper", "largest"), [("96", "a4", "95"), ("140", "a3", "138")])
def test_too_large_radius_is_one_line_exit_2(tmp_path, radius, paper, largest):
    out = tmp_path / "big.pdf"
    result = run("--circumradius-mm", radius, "--paper", paper, "-o", str(out))
    assert result.exit_code == 2
    line = one_error_line(result)
    assert "does not fit" in line and f"at most {largest} mm" in line
    assert not out.exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--circumradius-mm", "0"], "must be positive"),
        (["--dpi", "20"], "dpi"),
        (["-o", "/no/such/folder/p.pdf"], "/no/such/folder"),
    ],
)
def test_other_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    result = run("-o", str(tmp_path / "p.png"), *args)
    assert result.exit_code == 2
    assert needle in one_error_line(result)


def test_unknown_paper_is_rejected(tmp_path):
    result = run("--paper", "b5", "-o", str(tmp_path / "p.pdf"))
    assert result.exit_code == 2
    assert "b5" in result.stderr and not (tmp_path / "p.pdf").exists()


def test_help_teaches_printing_at_full_scale():
    result = runner.invoke(app, ["pattern", "dodecagon", "--help"], terminal_width=200)
    assert result.exit_code == 0
    text = " ".join(result.stdout.split())
    for needle in ("100 %", "fit to page", "scale bar", "100.0 mm", "--circumradius-mm", "--dpi"):
        assert needle in text
