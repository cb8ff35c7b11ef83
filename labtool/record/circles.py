"""The circle patterns in the recording: concentric circles (book 3.4) and two intersecting circles
(3.3).

Entities (``k`` = the circle's index in the layout's ``edges``)::

    world/pattern/circles                   the printed edge circles, closed 3D line strips
                                            (z = 0, mm), labelled by k, static
    world/cam/image/features/edge_points    detected edge points (Points2D, class id = k)
    world/cam/image/features/ellipses       the ellipse fitted to each circle's edge points
                                            (closed LineStrips2D, class id = k)
    world/cam/image/model/circles           the printed circles (radius plus the estimated ink
                                            spread) projected with the solved camera and the view's
                                            pose, lens distortion included (used views only)
    world/cam/image/residuals_x100/edges    observed -> model edge residuals along the ellipse
                                            normal, scaled x100 (used views)

plus the camera results of :class:`~labtool.record.recorders.CameraResultRecorder`.
Features (``features/<frame>.json``): ``{ok, edge_points: one (M_k, 2) px list per circle}``;
residuals (``results/residuals.json`` ``views[i]``): ``{edge_points (M, 2) px, edge_residuals (M,)
px}``, the refinement's signed normal distances (positive: the edge lies on the paper side of the
model circle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from ..errors import LabtoolError, RecordingError
from ..session import FrameRecord
from ._common import (
    EDGE_COLOR,
    EDGE_RES_COLOR,
    FIT_COLOR,
    IMAGE,
    MODEL_COLOR,
    PATTERN_COLOR,
    RESIDUAL_SCALE,
    StoreView,
    ViewItem,
    closed,
    points_array,
    to_rerun_px,
)
from .recorders import CameraResultRecorder, _pose, register

N_SAMPLES = 180
"""Points per drawn circle or ellipse."""


@dataclass
class CircleFeatures:
    """A frame's identified circle edges: one (M_k, 2) px array per layout edge."""

    edges: list[np.ndarray]

    @classmethod
    def parse(cls, features: dict[str, Any] | None, where: str, n_edges: int) -> CircleFeatures:
        """The features of an ``ok`` frame, else none; :class:`RecordingError` if malformed."""
        if not features or not features.get("ok"):
            return cls([])
        pts = features.get("edge_points")
        if not isinstance(pts, list):
            raise RecordingError(f"{where}: circle features need 'edge_points', one list per circle")
        if n_edges and len(pts) != n_edges:
            raise RecordingError(f"{where}: {len(pts)} circle edges, the printed pattern has {n_edges}")
        return cls([points_array(p, where, f"edge_points[{k}]") for k, p in enumerate(pts)])


def circle_edges(store: StoreView, pattern: str) -> list[dict[str, Any]]:
    """The layout's edge circles (``{centre_mm, radius_mm, dark_inside, ...}``) as printed: from the
    print step that recorded them (measured scale), else the pattern's defaults."""
    for state in store.step_states():
        layout = state.get("layout")
        if state.get("pattern") == pattern and isinstance(layout, dict) and "edges" in layout:
            return list(layout["edges"])
    from ..patterns.circles import concentric_layout, intersecting_circles_layout

    if pattern == "concentric":
        return list(concentric_layout(paper=None).parameters["edges"])
    return list(intersecting_circles_layout(paper=None).parameters["edges"])


def _polarity(edge: dict[str, Any]) -> float:
    """+1 ink inside the edge, -1 outside, 0 a stroke's centre line (as in the refinement)."""
    if edge.get("centre_line"):
        return 0.0
    return 1.0 if edge.get("dark_inside") else -1.0


def _fitted(points: np.ndarray) -> np.ndarray | None:
    """The ellipse fitted to ``points`` (N, 2), or None if they do not make one."""
    from ..geometry.conics import fit_ellipse

    if len(points) < 5:
        return None
    try:
        return fit_ellipse(points)
    except (LabtoolError, np.linalg.LinAlgError):
        return None


def _circle_points(centre: Any, radius: float) -> np.ndarray:
    t = np.linspace(0.0, 2 * np.pi, N_SAMPLES, endpoint=False)
    c = np.asarray(centre, float)
    return np.c_[c[0] + radius * np.cos(t), c[1] + radius * np.sin(t), np.zeros(N_SAMPLES)]


class CirclesRecorder(CameraResultRecorder):
    """A pattern of printed circles whose edges are fitted by ellipses."""

    frame_entities = (
        "features/edge_points",
        "features/ellipses",
        "model/circles",
        "residuals_x100/edges",
    )

    def __init__(self, store: StoreView) -> None:
        super().__init__(store)
        self.edges = circle_edges(store, self.capture_patterns[0])

    @property
    def frustum_mm(self) -> float:
        return max((float(e["radius_mm"]) for e in self.edges), default=80.0)

    def log_static(self, rec: rr.RecordingStream) -> None:
        strips = [closed(_circle_points(e["centre_mm"], float(e["radius_mm"]))) for e in self.edges]
        rec.log(
            "world/pattern/circles",
            rr.LineStrips3D(
                strips,
                colors=[PATTERN_COLOR],
                radii=0.5,
                labels=[str(k) for k in range(len(strips))],
                class_ids=np.arange(len(strips), dtype=np.uint16),
            ),
            static=True,
        )

    def _model_circles(self, item: ViewItem | None) -> list[np.ndarray]:
        """The printed circles projected into the frame with the solved camera (used views)."""
        from ..models.camera import CameraModel

        cam = self._camera
        cal = self.store.calibration or {}
        if item is None or not item.used or item.pose is None or cam is None:
            return []
        model = CameraModel(cam[0], np.asarray(cal.get("dist") or np.zeros(5), float), cam[1])
        R, t = _pose(item.pose)
        ink = float((cal.get("edges") or {}).get("ink_mm") or 0.0)
        out = []
        for e in self.edges:
            X = _circle_points(e["centre_mm"], float(e["radius_mm"]) + _polarity(e) * ink)
            if np.all((X @ R.T + t)[:, 2] > 0):
                out.append(closed(model.project(X, R, t)))
        return out

    def log_frame(
        self,
        rec: rr.RecordingStream,
        record: FrameRecord,
        features: dict[str, Any] | None,
        item: ViewItem | None,
    ) -> None:
        from ..geometry.conics import sample_ellipse, sampson_distance

        where = str(self.store.features_path(record))
        f = CircleFeatures.parse(features, where, len(self.edges))
        empty = np.zeros((0, 2))
        E = np.vstack(f.edges) if f.edges else empty
        cls = np.concatenate([np.full(len(p), k) for k, p in enumerate(f.edges)]) if f.edges else np.zeros(0)
        rec.log(
            f"{IMAGE}/features/edge_points",
            rr.Points2D(to_rerun_px(E), class_ids=cls.astype(np.uint16), colors=[EDGE_COLOR], radii=1.0),
        )
        conics = [_fitted(p) for p in f.edges]
        fits = [(k, c) for k, c in enumerate(conics) if c is not None]
        angles = np.linspace(0.0, 2 * np.pi, N_SAMPLES, endpoint=False)
        rec.log(
            f"{IMAGE}/features/ellipses",
            rr.LineStrips2D(
                [to_rerun_px(closed(sample_ellipse(c, angles))) for _, c in fits],
                class_ids=np.array([k for k, _ in fits], np.uint16),
                colors=[FIT_COLOR],
                radii=0.5,
            ),
        )
        rec.log(
            f"{IMAGE}/model/circles",
            rr.LineStrips2D(
                [to_rerun_px(s) for s in self._model_circles(item)], colors=[MODEL_COLOR], radii=0.5
            ),
        )
        eo, evec = empty, empty
        residual = item.residual if item is not None and item.used else None
        if residual is not None and fits:
            res_where = f"{self.store.session.root / 'results' / 'residuals.json'} ({record.file})"
            ep = points_array(residual.get("edge_points", []), res_where, "edge_points")
            er = np.asarray(residual.get("edge_residuals", []), float).reshape(-1)
            if len(ep) and len(ep) == len(er):
                # each point belongs to the circle whose fitted ellipse it lies on
                d = np.abs(np.stack([sampson_distance(c, ep) for _, c in fits]))
                nearest = np.argmin(d, axis=0)
                m = np.c_[ep, np.ones(len(ep))]
                grad = np.stack([m @ c for _, c in fits])[nearest, np.arange(len(ep)), :2]
                outward = grad / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)[:, None]
                pol = np.array([_polarity(self.edges[fits[j][0]]) for j in nearest])
                sgn = np.where(pol != 0, np.sign(pol), 1.0)
                eo, evec = ep, -(er * sgn)[:, None] * outward * RESIDUAL_SCALE
        rec.log(
            f"{IMAGE}/residuals_x100/edges",
            rr.Arrows2D(origins=to_rerun_px(eo), vectors=evec, colors=[EDGE_RES_COLOR], radii=0.5),
        )


@register
class ConcentricRecorder(CirclesRecorder):
    """Two concentric circles (an annulus or two outlines)."""

    name = "concentric"
    capture_patterns = ("concentric",)
    solve_methods = ("concentric",)


@register
class IntersectingCirclesRecorder(CirclesRecorder):
    """Two intersecting circles (discs or outlines)."""

    name = "intersecting-circles"
    capture_patterns = ("intersecting-circles",)
    solve_methods = ("intersecting-circles",)
