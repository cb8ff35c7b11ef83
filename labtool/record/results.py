"""Result documents and scalars shared by the recorders: the solved camera (``results/camera``,
``results/intrinsics/*``) and RMS series (``results/rms/per_iteration``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr


def fmt(v: float | None, spec: str) -> str:
    """``format(v, spec)``, or '' for None."""
    return "" if v is None else format(float(v), spec)


def _dist5(d: Any) -> np.ndarray:
    return np.r_[np.asarray(d if d is not None else [], float).ravel(), np.zeros(5)][:5]


def camera_markdown(cal: dict[str, Any], truth: dict[str, Any] | None = None) -> str:
    """The solved camera (``results/calibration.json``) as a markdown document: K and distortion
    with standard deviations (and the simulator's ground truth if known), RMS and the view audit."""
    K = np.asarray(cal["K"], float)
    d = _dist5(cal.get("dist"))
    std = cal.get("std", {}) or {}
    views = cal.get("views", []) or []
    w, h = cal.get("image_size", ["?", "?"])
    tK = np.asarray(truth["K"], float) if truth and "K" in truth else None
    td = _dist5(truth.get("dist")) if tK is not None and truth is not None else None
    rows = [
        ("fx (px)", K[0, 0], "fx", None if tK is None else tK[0, 0]),
        ("fy (px)", K[1, 1], "fy", None if tK is None else tK[1, 1]),
        ("cx (px)", K[0, 2], "cx", None if tK is None else tK[0, 2]),
        ("cy (px)", K[1, 2], "cy", None if tK is None else tK[1, 2]),
        ("skew (px)", K[0, 1], "skew", None if tK is None else tK[0, 1]),
    ]
    for i, n in enumerate(("k1", "k2", "p1", "p2", "k3")):
        rows.append((n, d[i], n, None if td is None else td[i]))
    used = sum(1 for v in views if v.get("used"))
    rms = cal.get("rms_px")
    out = [
        f"# Camera ({cal.get('method', '?')}, {w} x {h} px)",
        "",
        f"RMS residual **{fmt(rms, '.4f')} px**, {used} of {len(views)} views used, "
        f"{len(cal.get('rms_history', []) or [])} refinement iterations.",
        "",
        "| parameter | value | std | " + ("truth (sim) |" if tK is not None else ""),
        "|---|---:|---:|" + ("---:|" if tK is not None else ""),
    ]
    for label, val, key, tv in rows:
        s = std.get(key)
        spec = ".3f" if "px" in label else ".6g"
        cells = [label, fmt(val, spec), "fixed" if s is None else f"{float(s):.2g}"]
        if tK is not None:
            cells.append(fmt(tv, spec))
        out.append("| " + " | ".join(cells) + " |")
    lens = cal.get("lens_model")
    if isinstance(lens, dict) and lens.get("model"):
        out += ["", f"Lens model **{lens['model']}**: {lens.get('reason', '')}"]
    edges = cal.get("edges")
    if isinstance(edges, dict) and edges.get("ink_mm") is not None:
        out += ["", f"Printed-edge offset (ink spread) {fmt(edges['ink_mm'], '.4f')} mm."]
    out += ["", "K (px, pixel centres at integers) =", "", "```"]
    out += ["  ".join(f"{x:12.4f}" for x in row) for row in K]
    out += ["```", "", "## Views", ""]
    out += views_table(views)
    return "\n".join(out)


def views_table(views: Sequence[dict[str, Any]]) -> list[str]:
    """The view audit (file, used, tilt, RMS, reason) as markdown table lines."""
    out = ["| view | used | tilt (deg) | RMS (px) | reason |", "|---|---|---:|---:|---|"]
    for v in views:
        used_s = "yes" if v.get("used") else "no"
        out.append(
            f"| {v.get('file', '?')} | {used_s} | {fmt(v.get('tilt_deg'), '.1f')} "
            f"| {fmt(v.get('rms_px'), '.4f')} | {v.get('reason', '')} |"
        )
    return out


def log_rms_history(rec: rr.RecordingStream, values: Sequence[float]) -> None:
    """The RMS (px) per refinement iteration at ``results/rms/per_iteration`` (timeline
    ``iteration``)."""
    rec.log(
        "results/rms/per_iteration", rr.SeriesLines(names="RMS per iteration (px)", widths=2.0), static=True
    )
    rec.reset_time()
    for i, r in enumerate(values):
        rec.set_time("iteration", sequence=i)
        rec.log("results/rms/per_iteration", rr.Scalars(float(r)))
    rec.reset_time()


def log_camera_results(
    rec: rr.RecordingStream, cal: dict[str, Any], truth: dict[str, Any] | None = None
) -> None:
    """The solved camera: ``results/camera`` (markdown), static ``results/intrinsics/*`` scalars and
    the RMS per refinement iteration on the ``iteration`` timeline."""
    rec.log(
        "results/camera",
        rr.TextDocument(camera_markdown(cal, truth), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    K = np.asarray(cal["K"], float)
    d = _dist5(cal.get("dist"))
    values = {
        "fx": K[0, 0],
        "fy": K[1, 1],
        "cx": K[0, 2],
        "cy": K[1, 2],
        "skew": K[0, 1],
        "k1": d[0],
        "k2": d[1],
        "p1": d[2],
        "p2": d[3],
        "k3": d[4],
    }
    if cal.get("rms_px") is not None:
        values["rms_px"] = float(cal["rms_px"])
    for name, v in values.items():
        rec.log(f"results/intrinsics/{name}", rr.Scalars(float(v)), static=True)
    log_rms_history(rec, cal.get("rms_history", []) or [])
