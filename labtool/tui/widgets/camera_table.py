"""The camera model of a calibration: K and the distortion coefficients with their standard
deviations, and the RMS residual, as a compact two-block table (fits 80 columns)."""

from __future__ import annotations

import math
from typing import Any

from rich.table import Table
from textual.widgets import Static

INTRINSICS = (("fx", 0, 0), ("fy", 1, 1), ("cx", 0, 2), ("cy", 1, 2), ("skew", 0, 1))
DISTORTION = ("k1", "k2", "p1", "p2", "k3")


def _std(std: dict[str, Any], name: str) -> str:
    s = std.get(name)
    return "fixed" if s is None else f"±{s:.2g}"


def camera_table(cal: dict[str, Any]) -> Table:
    """A rich table of ``cal`` (the ``calibration.json`` / ``CalibrationResult.to_dict`` schema)."""
    K, d, std = cal["K"], cal["dist"], cal.get("std", {}) or {}
    w, h = cal.get("image_size", ("?", "?"))
    rms = cal.get("rms_px")
    rms_text = "n/a" if rms is None or not math.isfinite(rms) else f"{rms:.4f} px"
    t = Table(
        title=f"{cal.get('method', 'camera')} {w}x{h}   RMS {rms_text}",
        box=None,
        show_header=False,
        show_edge=False,
        pad_edge=False,
        expand=False,
        title_justify="left",
        title_style="bold",
    )
    for i, justify in enumerate(("left", "right", "left") * 2):
        t.add_column(
            justify=justify, no_wrap=True, style="bold" if i % 3 == 0 else "", min_width=5 if i == 3 else None
        )
    for (name, i, j), dname in zip(INTRINSICS, DISTORTION, strict=True):
        k = DISTORTION.index(dname)
        t.add_row(
            name,
            f"{K[i][j]:.3f}",
            _std(std, name),
            dname,
            f"{d[k]:.6g}" if k < len(d) else "",
            _std(std, dname),
        )
    return t


class CameraTable(Static):
    """Shows :func:`camera_table` of a calibration dict (:meth:`set_calibration`)."""

    DEFAULT_CSS = """
    CameraTable {
        height: auto;
        padding: 0 1;
    }
    """

    def set_calibration(self, cal: dict[str, Any]) -> None:
        self.update(camera_table(cal))
