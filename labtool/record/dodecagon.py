"""The dodecagon (book 3.2) in the recording.

Entities::

    world/pattern/outline                   the dodecagon as a closed 3D line strip (z = 0), static
    world/pattern/vertices                  its 12 vertices, labelled 0..11, static
    world/cam/image/features/vertices       detected vertices (Points2D, labelled 0..11)
    world/cam/image/features/edge_points    detected edge points (Points2D, class id = side)
    world/cam/image/residuals_x100/vertices observed -> model vertex residuals, scaled x100
    world/cam/image/residuals_x100/edges    observed -> model edge residuals (along the side's
                                            normal), scaled x100

plus the camera results of :class:`~labtool.record.recorders.CameraResultRecorder`.
Features (``features/<frame>.json``): ``{ok, vertices (12, 2) px, edge_points: 12 lists of
(M_k, 2) px}``; residuals (``results/residuals.json`` ``views[i]``): ``{vertex_residuals (12, 2) px
(model - observed), edge_points (M, 2) px, edge_residuals (M,) px (signed distance along the side
normal)}``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from ..errors import RecordingError
from ..session import FrameRecord
from ._common import (
    EDGE_COLOR,
    EDGE_RES_COLOR,
    IMAGE,
    PATTERN_COLOR,
    RESIDUAL_SCALE,
    VERTEX_COLOR,
    VERTEX_RES_COLOR,
    ViewItem,
    points_array,
    to_rerun_px,
)
from .recorders import CameraResultRecorder, register

DEFAULT_CIRCUMRADIUS_MM = 80.0


@dataclass
class PolygonFeatures:
    """A frame's detected polygon: ``vertices`` (N, 2) px and the edge points of each side."""

    vertices: np.ndarray
    sides: list[np.ndarray]

    @classmethod
    def parse(cls, features: dict[str, Any] | None, where: str) -> PolygonFeatures:
        """The features of an ``ok`` frame, else empty; :class:`RecordingError` if malformed."""
        if not features or not features.get("ok"):
            return cls(np.zeros((0, 2)), [])
        if "vertices" not in features or "edge_points" not in features:
            raise RecordingError(f"{where}: dodecagon features need 'vertices' and 'edge_points'")
        sides = features["edge_points"]
        if not isinstance(sides, list):
            raise RecordingError(f"{where}: edge_points is not a list of sides")
        return cls(
            points_array(features["vertices"], where, "vertices"),
            [points_array(p, where, f"edge_points[{k}]") for k, p in enumerate(sides)],
        )


def side_normals(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unit normals (M, 2) of the polygon side nearest each point, oriented as in the refinement
    (``n = (-t_y, t_x)`` for the side from vertex k to k+1), so ``-residual * n`` points from the
    observed edge point to the model side."""
    V = np.asarray(vertices, float)
    A, B = V, np.roll(V, -1, axis=0)
    T = B - A
    L2 = np.maximum(np.einsum("ij,ij->i", T, T), 1e-12)
    P = np.asarray(points, float)
    s = np.clip(((P[:, None, :] - A[None]) * T[None]).sum(-1) / L2[None], 0.0, 1.0)
    foot = A[None] + s[..., None] * T[None]
    k = np.argmin(np.linalg.norm(P[:, None, :] - foot, axis=-1), axis=1)
    Tn = T / np.sqrt(L2)[:, None]
    return np.c_[-Tn[k, 1], Tn[k, 0]]


def log_polygon(rec: rr.RecordingStream, circumradius_mm: float, n_sides: int = 12) -> None:
    """The regular polygon of ``circumradius_mm`` in the pattern plane (z = 0, mm), static.

    Vertex ``k`` is at the angle used by :func:`labtool.patterns.dodecagon.regular_polygon_vertices`
    (the calibration target), so the labels match the detected vertices.
    """
    from ..patterns.dodecagon import regular_polygon_vertices

    V = regular_polygon_vertices(circumradius_mm, n_sides)
    V3 = np.c_[V, np.zeros(len(V))]
    rec.log(
        "world/pattern/outline",
        rr.LineStrips3D([np.vstack([V3, V3[:1]])], colors=[PATTERN_COLOR], radii=0.5),
        static=True,
    )
    rec.log(
        "world/pattern/vertices",
        rr.Points3D(V3, labels=[str(k) for k in range(n_sides)], colors=[VERTEX_COLOR], radii=1.5),
        static=True,
    )


def printed_circumradius_mm(states: Any) -> float:
    """The printed dodecagon's circumradius (mm), from the step that recorded one (default 80)."""
    for step in states:
        if "circumradius_mm" in step:
            return float(step["circumradius_mm"])
    return DEFAULT_CIRCUMRADIUS_MM


@register
class DodecagonRecorder(CameraResultRecorder):
    """The printed dodecagon: vertices, edge points per side and their residuals."""

    name = "dodecagon"
    capture_patterns = ("dodecagon",)
    solve_methods = ("dodecagon",)
    frame_entities = (
        "features/vertices",
        "features/edge_points",
        "residuals_x100/vertices",
        "residuals_x100/edges",
    )

    @property
    def frustum_mm(self) -> float:
        return printed_circumradius_mm(self.store.step_states())

    def log_static(self, rec: rr.RecordingStream) -> None:
        log_polygon(rec, self.frustum_mm)

    def log_frame(
        self,
        rec: rr.RecordingStream,
        record: FrameRecord,
        features: dict[str, Any] | None,
        item: ViewItem | None,
    ) -> None:
        where = str(self.store.features_path(record))
        f = PolygonFeatures.parse(features, where)
        empty = np.zeros((0, 2))
        V = f.vertices
        E = np.vstack(f.sides) if f.sides else empty
        side = np.concatenate([np.full(len(p), k) for k, p in enumerate(f.sides)]) if f.sides else np.zeros(0)
        rec.log(
            f"{IMAGE}/features/vertices",
            rr.Points2D(
                to_rerun_px(V), labels=[str(k) for k in range(len(V))], colors=[VERTEX_COLOR], radii=3.0
            ),
        )
        rec.log(
            f"{IMAGE}/features/edge_points",
            rr.Points2D(to_rerun_px(E), class_ids=side.astype(np.uint16), colors=[EDGE_COLOR], radii=1.0),
        )
        vo, vv, eo, evec = empty, empty, empty, empty
        residual = item.residual if item is not None and item.used else None
        if residual is not None and len(V):
            res_where = f"{self.store.session.root / 'results' / 'residuals.json'} ({record.file})"
            vr = points_array(residual.get("vertex_residuals", []), res_where, "vertex_residuals")
            if len(vr) == len(V):
                vo, vv = V, vr * RESIDUAL_SCALE
            ep = points_array(residual.get("edge_points", []), res_where, "edge_points")
            er = np.asarray(residual.get("edge_residuals", []), float).reshape(-1)
            if len(ep) and len(ep) == len(er) and len(V) >= 3:
                eo, evec = ep, -er[:, None] * side_normals(V, ep) * RESIDUAL_SCALE
        rec.log(
            f"{IMAGE}/residuals_x100/vertices",
            rr.Arrows2D(origins=to_rerun_px(vo), vectors=vv, colors=[VERTEX_RES_COLOR], radii=1.0),
        )
        rec.log(
            f"{IMAGE}/residuals_x100/edges",
            rr.Arrows2D(origins=to_rerun_px(eo), vectors=evec, colors=[EDGE_RES_COLOR], radii=0.5),
        )
