"""Line-based distortion (book 3.5, the dodecagon with extended edges) in the recording.

Entities (``k`` = the line's index in the frame's features, sides in vertex order)::

    world/pattern/outline, vertices         the dodecagon, as for the dodecagon pattern, static
    world/pattern/lines                     the printed extended edges (closed 3D outlines, mm), static
    world/cam/image/features/lines/central  edge points between each side's vertices (class id = k)
    world/cam/image/features/lines/outer    edge points on the extensions (class id = k)
    world/cam/image/model/lines             per line, the straight line the corrected points fit,
                                            drawn through the estimated distortion back into the
                                            image (LineStrips2D, class id = k)
    world/cam/image/residuals_x100/lines    observed point -> that model line, scaled x100
    results/distortion                      the model, straightness before/after, views (markdown)
    results/distortion/<name>               k1, k2, p1, p2, s1, s2 (normalised), static scalars
    results/straightness/<when>             plumb-line RMS before / after (px), static scalars
    results/rms/per_iteration               the straightness RMS (px) per refit iteration

Features (``features/<frame>.json``): ``{ok, lines: [{name, central (N, 2) px, outer (M, 2) px}]}``;
results: ``results/calibration.json`` with ``method = "lines"`` and ``distortion_model``
(:meth:`labtool.calib.distortion_lines.BookDistortion.to_dict`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from ..errors import InputError, RecordingError
from ..session import FrameRecord
from ._common import (
    EDGE_COLOR,
    EDGE_RES_COLOR,
    IMAGE,
    MODEL_COLOR,
    PATTERN_COLOR,
    RESIDUAL_SCALE,
    VERTEX_COLOR,
    StoreView,
    ViewItem,
    closed,
    points_array,
    to_rerun_px,
)
from .dodecagon import log_polygon, printed_circumradius_mm
from .recorders import PatternRecorder, register
from .results import fmt, log_rms_history, views_table

N_SAMPLES = 60
"""Points per drawn model line."""


@dataclass
class LineFeatures:
    """A frame's extended edges: per line its name and central and outer points (px)."""

    names: list[str]
    central: list[np.ndarray]
    outer: list[np.ndarray]

    @classmethod
    def parse(cls, features: dict[str, Any] | None, where: str) -> LineFeatures:
        """The features of an ``ok`` frame, else none; :class:`RecordingError` if malformed."""
        if not features or not features.get("ok"):
            return cls([], [], [])
        lines = features.get("lines")
        if not isinstance(lines, list) or not all(isinstance(ln, dict) for ln in lines):
            raise RecordingError(f"{where}: line features need 'lines', a list of {{name, central, outer}}")
        return cls(
            [str(ln.get("name", k)) for k, ln in enumerate(lines)],
            [points_array(ln.get("central", []), where, f"lines[{k}].central") for k, ln in enumerate(lines)],
            [points_array(ln.get("outer", []), where, f"lines[{k}].outer") for k, ln in enumerate(lines)],
        )


def _classes(groups: list[np.ndarray]) -> np.ndarray:
    return (
        np.concatenate([np.full(len(p), k) for k, p in enumerate(groups)]) if groups else np.zeros(0)
    ).astype(np.uint16)


def straight_model(model: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model line of one line's observed ``points`` (N, 2) px under the distortion ``model``
    (:class:`~labtool.calib.distortion_lines.BookDistortion`): the corrected points' total
    least-squares line, sampled over their extent and distorted back into the image, and each
    point's foot on it in the image. Returns ``(strip (N_SAMPLES, 2), feet (N, 2))``."""
    c = model.correct(points)
    mean = c.mean(axis=0)
    _, _, vt = np.linalg.svd(c - mean, full_matrices=False)
    d = vt[0]
    s = (c - mean) @ d
    ts = np.linspace(s.min(), s.max(), N_SAMPLES)
    strip = model.distort(mean + ts[:, None] * d)
    feet = model.distort(mean + s[:, None] * d)
    return strip, feet


@register
class LinesRecorder(PatternRecorder):
    """The extended-edge dodecagon for line-based distortion: lines, their model and residuals."""

    name = "extended-edges"
    capture_patterns = ("extended-edges",)
    solve_methods = ("lines",)
    frame_entities = (
        "features/lines/central",
        "features/lines/outer",
        "model/lines",
        "residuals_x100/lines",
    )
    documents = (("results/distortion", "Distortion"),)
    world_title = "The printed pattern (mm)"

    def __init__(self, store: StoreView) -> None:
        super().__init__(store)
        self.model = None
        cal = store.calibration or {}
        if cal.get("method") == "lines" and cal.get("distortion_model"):
            from ..calib.distortion_lines import BookDistortion

            try:
                self.model = BookDistortion.from_dict(cal["distortion_model"])
            except InputError as exc:
                raise RecordingError(
                    f"{store.session.root / 'results' / 'calibration.json'}: {exc}"
                ) from None

    def _print_step(self) -> dict[str, Any]:
        return next((s for s in self.store.recipe_steps() if s.get("kind") == "print_pattern"), {})

    def log_static(self, rec: rr.RecordingStream) -> None:
        from ..patterns.dodecagon import dodecagon_layout
        from ..patterns.layout import Polygon

        radius = printed_circumradius_mm(self.store.step_states())
        log_polygon(rec, radius)
        step = self._print_step()
        try:
            layout = dodecagon_layout(
                radius,
                str(step.get("paper", "a4")),
                extended_edges=True,
                edge_width_mm=float(step.get("edge_width_mm", 0.6)),
            )
        except InputError:
            return  # a sheet the current layout cannot make: the outline is enough
        strokes = [s.vertices for s in layout.shapes[1:13] if isinstance(s, Polygon)]
        rec.log(
            "world/pattern/lines",
            rr.LineStrips3D(
                [closed(np.c_[v, np.zeros(len(v))]) for v in strokes], colors=[PATTERN_COLOR], radii=0.3
            ),
            static=True,
        )

    def log_frame(
        self,
        rec: rr.RecordingStream,
        record: FrameRecord,
        features: dict[str, Any] | None,
        item: ViewItem | None,
    ) -> None:
        f = LineFeatures.parse(features, str(self.store.features_path(record)))
        empty = np.zeros((0, 2))
        for part, groups, color in (("central", f.central, VERTEX_COLOR), ("outer", f.outer, EDGE_COLOR)):
            pts = np.vstack(groups) if groups else empty
            rec.log(
                f"{IMAGE}/features/lines/{part}",
                rr.Points2D(to_rerun_px(pts), class_ids=_classes(groups), colors=[color], radii=1.0),
            )
        strips, ids, origins, vectors = [], [], [], []
        if self.model is not None and item is not None and item.used:
            for k, (a, b) in enumerate(zip(f.central, f.outer, strict=True)):
                pts = np.vstack([a, b])
                if len(pts) < 2:
                    continue
                strip, feet = straight_model(self.model, pts)
                strips.append(to_rerun_px(strip))
                ids.append(k)
                origins.append(pts)
                vectors.append((feet - pts) * RESIDUAL_SCALE)
        rec.log(
            f"{IMAGE}/model/lines",
            rr.LineStrips2D(strips, class_ids=np.array(ids, np.uint16), colors=[MODEL_COLOR], radii=0.5),
        )
        rec.log(
            f"{IMAGE}/residuals_x100/lines",
            rr.Arrows2D(
                origins=to_rerun_px(np.vstack(origins) if origins else empty),
                vectors=np.vstack(vectors) if vectors else empty,
                colors=[EDGE_RES_COLOR],
                radii=0.5,
            ),
        )

    def log_results(self, rec: rr.RecordingStream) -> None:
        cal = self.store.calibration
        if not cal or cal.get("method") != "lines":
            return
        rec.log(
            "results/distortion",
            rr.TextDocument(distortion_markdown(cal), media_type=rr.MediaType.MARKDOWN),
            static=True,
        )
        params = (cal.get("distortion_model") or {}).get("params") or {}
        for name, v in params.items():
            rec.log(f"results/distortion/{name}", rr.Scalars(float(v)), static=True)
        for when, v in (cal.get("straightness_rms_px") or {}).items():
            if v is not None:
                rec.log(f"results/straightness/{when}_px", rr.Scalars(float(v)), static=True)
        history = [h.get("rms_px") for h in cal.get("history") or [] if isinstance(h, dict)]
        log_rms_history(rec, [h for h in history if h is not None])


def distortion_markdown(cal: dict[str, Any]) -> str:
    """A line-based distortion result (``calibration.json``, ``method = "lines"``) as markdown."""
    dm = cal.get("distortion_model") or {}
    params = dm.get("params") or {}
    ident = dm.get("identifiable") or {}
    st = cal.get("straightness_rms_px") or {}
    w, h = cal.get("image_size", ["?", "?"])
    views = cal.get("views") or []
    centre = ", ".join(fmt(c, ".2f") for c in dm.get("centre_px", []))
    out = [
        f"# Lens distortion from straight lines ({w} x {h} px)",
        "",
        f"Plumb-line RMS **{fmt(st.get('before'), '.4f')} px** before, "
        f"**{fmt(st.get('after'), '.4f')} px** after correction; "
        f"{sum(1 for v in views if v.get('used'))} of {len(views)} views, "
        f"{len(cal.get('lines') or [])} lines.",
        "",
        f"Model `{dm.get('model', '?')}` about the centre ({centre}) px, scale rho "
        f"{fmt(dm.get('rho_px'), '.1f')} px.",
        "",
        "| parameter | value (normalised) |",
        "|---|---:|",
    ]
    out += [f"| {k} | {fmt(v, '.6g')} |" for k, v in params.items()]
    if ident:
        out += [
            "",
            "Determined by straight lines: " + ", ".join(f"{k} = {fmt(v, '.6g')}" for k, v in ident.items()),
        ]
    out += ["", "## Views", ""]
    out += views_table(views)
    lines = cal.get("lines") or []
    if lines:
        out += ["", "## Lines", "", "| line | before (px) | after (px) |", "|---|---:|---:|"]
        out += [
            f"| {ln.get('name', '?')} | {fmt(ln.get('before_px'), '.4f')} "
            f"| {fmt(ln.get('after_px'), '.4f')} |"
            for ln in lines
        ]
    return "\n".join(out)
