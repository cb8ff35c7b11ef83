"""Readable terminal tables of calibration results (rich), from the JSON form of a result."""

from __future__ import annotations

import math
from typing import Any


def print_calibration(data: dict[str, Any], console=None) -> None:
    """Print K and distortion with standard deviations, the RMS and the view audit.

    ``data`` is :meth:`labtool.calib.polygon.CalibrationResult.to_dict` (the ``--json`` schema).
    """
    from rich.console import Console
    from rich.table import Table

    con = console or Console()
    K, d, s = data["K"], data["dist"], data.get("std", {})
    w, h = data["image_size"]
    t = Table(title=f"camera ({data.get('method', '')}, {w}x{h})", show_edge=False)
    t.add_column("parameter")
    t.add_column("value", justify="right")
    t.add_column("std", justify="right")
    rows = [
        ("fx", K[0][0]),
        ("fy", K[1][1]),
        ("cx", K[0][2]),
        ("cy", K[1][2]),
        ("skew", K[0][1]),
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
    rms = data.get("rms_px")
    con.print(
        "RMS residual: "
        + ("n/a (linear solution)" if rms is None or not math.isfinite(rms) else f"{rms:.4f} px"),
        highlight=False,
    )
    v = Table(title="views", show_edge=False)
    for col in ("file", "used", "tilt", "rms px", "reason"):
        v.add_column(col)
    for r in data.get("views", []):
        v.add_row(
            str(r["file"]),
            "yes" if r["used"] else "no",
            "" if r.get("tilt_deg") is None else f"{r['tilt_deg']:.0f}",
            "" if r.get("rms_px") is None else f"{r['rms_px']:.3f}",
            r.get("reason", ""),
        )
    con.print(v)
