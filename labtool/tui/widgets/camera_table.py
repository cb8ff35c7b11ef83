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
    """A rich table of ``cal`` (the ``calibration.json`` / ``CalibrationResult.to_dict`` schema; a
    display pose or a line-based distortion model is shown with its own fields)."""
    if "mirror_normal" in cal or cal.get("K") is None:
        return _other_table(cal)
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


def _other_table(cal: dict[str, Any]) -> Table:
    """Display pose (annular mirror) or line-based distortion: key figures as two columns."""
    t = Table(box=None, show_header=False, show_edge=False, title_justify="left", title_style="bold")
    t.add_column(style="bold", no_wrap=True)
    t.add_column(justify="right")
    if "mirror_normal" in cal:
        t.title = "display pose  X_cam = R X_display + T"
        rows = [("rvec rad", cal["rvec"]), ("T mm", cal["T"]), ("normal", cal["mirror_normal"])]
        for name, v in rows:
            t.add_row(name, " ".join(f"{x:.4f}" for x in v))
        t.add_row("distance mm", f"{cal['mirror_distance_mm']:.2f}")
        t.add_row("pose angle", f"{cal['pose_angle_deg']:.1f} deg")
        t.add_row("RMS px", f"{cal['rms_px']:.4f}")
        t.add_row("points", str(cal["n_correspondences"]))
    else:
        t.title = "line-based distortion"
        for name, val in cal.get("distortion_model", {}).get("identifiable", {}).items():
            t.add_row(name, f"{val:.6g}")
        st = cal.get("straightness_rms_px", {})
        if st:
            t.add_row(
                "straightness",
                f"{st.get('before', float('nan')):.3f} -> {st.get('after', float('nan')):.3f} px",
            )
    return t
