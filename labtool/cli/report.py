"""Readable terminal tables of calibration results (rich)."""

from __future__ import annotations

import numpy as np


def print_calibration(result) -> None:
    """Print K, distortion with standard deviations, RMS and the view audit."""
    from rich.console import Console
    from rich.table import Table

    con = Console()
    cam = result.camera
    K, d, s = cam.K, cam.dist, result.std
    t = Table(title=f"camera ({result.method}, {cam.image_size[0]}x{cam.image_size[1]})", show_edge=False)
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("std", justify="right")
    rows = [
        ("fx", K[0, 0]),
        ("fy", K[1, 1]),
        ("cx", K[0, 2]),
        ("cy", K[1, 2]),
        ("skew", K[0, 1]),
        ("k1", d[0]),
        ("k2", d[1]),
        ("p1", d[2]),
        ("p2", d[3]),
        ("k3", d[4]),
    ]
    for name, val in rows:
        std = s.get(name)
        t.add_row(
            name,
            f"{val:.6g}" if name.startswith(("k", "p")) else f"{val:.3f}",
            "fixed" if std is None else f"{std:.2g}",
        )
    con.print(t)
    rms = "n/a (linear solution)" if not np.isfinite(result.rms_px) else f"{result.rms_px:.4f} px"
    con.print(f"RMS residual: {rms}")
    v = Table(title="views", show_edge=False)
    for col in ("file", "used", "tilt", "rms px", "reason"):
        v.add_column(col)
    for r in result.views:
        v.add_row(
            r.name,
            "yes" if r.used else "no",
            "" if r.tilt_deg is None else f"{r.tilt_deg:.0f}",
            "" if r.rms_px is None else f"{r.rms_px:.3f}",
            r.reason,
        )
    con.print(v)
