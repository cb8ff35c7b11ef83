"""What every part of the recording shares: constants, the pixel convention at the logging edge,
camera frustums and the session store read once (:class:`StoreView`)."""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from ..errors import RecordingError, SessionError
from ..session import FrameRecord, Session

RECORDING_FILE = "recording.rrd"
APPLICATION_ID = "labtool"
RESIDUAL_SCALE = 100.0
"""Residual vectors are drawn this many times longer than they are (entities ``residuals_x100``)."""
RERUN_PIXEL_OFFSET = 0.5
"""Added to labtool (OpenCV) pixel coordinates to get rerun's (pixel centres at +0.5)."""
IMAGE = "world/cam/image"
"""The entity of the current frame; per-frame overlays are logged below it."""

VERTEX_COLOR = (230, 60, 60)
EDGE_COLOR = (60, 200, 90)
MODEL_COLOR = (80, 160, 255)
FIT_COLOR = (255, 220, 0)
VERTEX_RES_COLOR = (255, 170, 0)
EDGE_RES_COLOR = (255, 0, 200)
USED_VIEW_COLOR = (80, 160, 255)
DROPPED_VIEW_COLOR = (230, 40, 40)
PATTERN_COLOR = (240, 240, 240)


def read_json(path: Path) -> Any | None:
    """``json.loads`` of a file, or None if it does not exist. Raises :class:`RecordingError` for a
    file that is not JSON."""
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RecordingError(
            f"{path}: cannot read it ({exc.__class__.__name__})", advice="restore the file from a backup"
        ) from None


def to_rerun_px(points: Any) -> np.ndarray:
    """labtool pixel coordinates (N, 2) -> rerun's (centre of the top-left pixel at (0.5, 0.5))."""
    return np.asarray(points, float).reshape(-1, 2) + RERUN_PIXEL_OFFSET


def rerun_pinhole_matrix(K: np.ndarray) -> np.ndarray:
    """The ``image_from_camera`` (3, 3) logged for a labtool K: the principal point + 0.5 px."""
    M = np.array(K, float).reshape(3, 3)
    M[0, 2] += RERUN_PIXEL_OFFSET
    M[1, 2] += RERUN_PIXEL_OFFSET
    return M


def points_array(value: Any, where: str, what: str) -> np.ndarray:
    """``value`` as an (N, 2) float array, or a :class:`RecordingError` naming ``where``/``what``."""
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        raise RecordingError(f"{where}: {what} is not a list of points") from None
    if arr.size == 0:
        return np.zeros((0, 2))
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise RecordingError(f"{where}: {what} has shape {arr.shape}, expected (N, 2) points")
    return arr


def closed(strip: np.ndarray) -> np.ndarray:
    """A polyline with its first point repeated at the end."""
    return np.vstack([strip, strip[:1]]) if len(strip) else strip


def log_view_pose(
    rec: rr.RecordingStream,
    entity: str,
    R: np.ndarray,
    t_mm: np.ndarray,
    K: np.ndarray,
    image_size: tuple[int, int],
    *,
    frustum_mm: float,
    color: tuple[int, int, int] | None = None,
    static: bool = False,
) -> None:
    """A camera pose as a pinhole frustum in the pattern's frame.

    ``R`` (3, 3) and ``t_mm`` (3,) map pattern points into the camera, ``x_cam = R @ X + t``.
    ``K`` (3, 3) px in labtool's pixel convention, ``image_size`` ``(width, height)`` px,
    ``frustum_mm`` the depth at which the image plane is drawn.
    """
    # x_cam = R X_pattern + t maps the parent (pattern/world) into the child (camera): ChildFromParent.
    rec.log(
        entity,
        rr.Transform3D(
            mat3x3=np.asarray(R, float),
            translation=np.asarray(t_mm, float),
            relation=rr.TransformRelation.ChildFromParent,
        ),
        static=static,
    )
    log_pinhole(rec, entity, K, image_size, frustum_mm=frustum_mm, color=color, static=static)


def log_pinhole(
    rec: rr.RecordingStream,
    entity: str,
    K: np.ndarray,
    image_size: tuple[int, int],
    *,
    frustum_mm: float,
    color: tuple[int, int, int] | None = None,
    static: bool = False,
) -> None:
    """The pinhole of a labtool camera (K in labtool's pixel convention) at ``entity``."""
    rec.log(
        entity,
        rr.Pinhole(
            image_from_camera=rerun_pinhole_matrix(K),
            resolution=[int(image_size[0]), int(image_size[1])],
            camera_xyz=rr.ViewCoordinates.RDF,  # labtool's camera frame: x right, y down, z forward
            image_plane_distance=float(frustum_mm),
            color=color,
        ),
        static=static,
    )


@dataclass
class ViewItem:
    """One frame's part of the solve: its view report (``calibration.json`` ``views[i]``), pose
    (``{rvec, t_mm}``, None if not solved) and residuals (``residuals.json`` ``views[i]``)."""

    view: dict[str, Any] = field(default_factory=dict)
    pose: dict[str, Any] | None = None
    residual: dict[str, Any] | None = None

    @property
    def used(self) -> bool:
        """Used by the solve (frames the solve never saw count as used: nothing says otherwise)."""
        return bool(self.view.get("used", True))


@dataclass
class StoreView:
    """The session store as the recorders read it, loaded once.

    ``calibration``/``residuals``: ``results/calibration.json`` and ``results/residuals.json`` (None
    if absent); ``by_file``: frame file -> :class:`ViewItem`; ``truth``: the simulator's ground
    truth of the first frame that carries one.
    """

    session: Session
    records: list[FrameRecord]
    calibration: dict[str, Any] | None
    residuals: dict[str, Any] | None
    by_file: dict[str, ViewItem]
    truth: dict[str, Any] | None

    @classmethod
    def load(cls, session: Session) -> StoreView:
        results = session.root / "results"
        cal = read_json(results / "calibration.json")
        res = read_json(results / "residuals.json")
        by_file: dict[str, ViewItem] = {}
        if isinstance(cal, dict):
            poses = cal.get("poses") or []
            res_views = (res.get("views") or []) if isinstance(res, dict) else []
            for i, v in enumerate(cal.get("views") or []):
                if not isinstance(v, dict):
                    raise RecordingError(f"{results / 'calibration.json'}: views[{i}] is not a view report")
                by_file[str(v.get("file"))] = ViewItem(
                    v,
                    poses[i] if i < len(poses) else None,
                    res_views[i] if i < len(res_views) else None,
                )
        records = session.frames()
        truth = next((r.meta["truth"] for r in records if isinstance(r.meta.get("truth"), dict)), None)
        return cls(session, records, cal if isinstance(cal, dict) else None, res, by_file, truth)

    def result(self, name: str) -> Any | None:
        """``results/NAME`` of the session (JSON), or None."""
        return read_json(self.session.root / "results" / name)

    def step_states(self) -> Sequence[dict[str, Any]]:
        """The stored outputs of every step that ran (``session.json`` ``steps``)."""
        return [s for s in self.session.data.get("steps", {}).values() if isinstance(s, dict)]

    def recipe_steps(self) -> list[dict[str, Any]]:
        """The raw ``[[steps]]`` tables of the session's recipe, as stored ([] if it does not parse:
        what the session says it ran, even for a recipe the current schema would refuse)."""
        try:
            data = tomllib.loads(self.session.recipe_text)
        except (tomllib.TOMLDecodeError, SessionError):
            return []
        steps = data.get("steps")
        return [s for s in steps if isinstance(s, dict)] if isinstance(steps, list) else []

    def features_path(self, record: FrameRecord) -> Path:
        """Where the features of ``record`` are stored (for messages)."""
        return self.session.root / "features" / (Path(record.file).stem + ".json")
