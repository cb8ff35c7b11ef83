"""Per-pattern recorders and the registry that picks them.

A :class:`PatternRecorder` says how one kind of pattern (or rig) appears in the recording: its
model in the world frame (:meth:`~PatternRecorder.log_static`), its results
(:meth:`~PatternRecorder.log_results`), the camera of each frame
(:meth:`~PatternRecorder.log_camera`) and the per-frame overlays on the image
(:meth:`~PatternRecorder.log_frame`). The writer chooses them by what the session says it holds,
never by guessing from a features file's keys:

- the frames of a ``capture_views`` step are drawn by the recorder of the step's ``pattern``; the
  frames of other step kinds (``place_mirror``, ``projector_scan``) by the recorder claiming the kind;
- the results by the recorder of ``results/calibration.json``'s ``method`` or, without one, of the
  recipe's ``solve`` step.

Adding a pattern: one module with a subclass, decorated with :func:`register`, imported in
``labtool/record/__init__.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import rerun as rr

from ..session import FrameRecord
from ._common import (
    DROPPED_VIEW_COLOR,
    IMAGE,
    USED_VIEW_COLOR,
    StoreView,
    ViewItem,
    log_view_pose,
)


class PatternRecorder:
    """Base of the per-pattern recorders (one instance per recording, built on the store).

    Class attributes, read by the registry and the writer:

    - ``name``: the registry key;
    - ``capture_patterns``: ``capture_views`` ``pattern`` values whose frames it draws;
    - ``step_kinds``: other step kinds whose frames it draws;
    - ``solve_methods``: ``solve`` ``method`` values (``calibration.json`` ``method``) whose results it
      draws;
    - ``frame_entities``: the overlays (paths below ``world/cam/image``) it logs on every frame, so
      that a frame without features never shows the previous frame's;
    - ``documents``: ``(entity, tab title)`` of its result text documents (the saved layout);
    - ``world_coordinates`` and ``world_title``: the frame of the ``world`` entity and its view's name.
    """

    name: ClassVar[str] = ""
    capture_patterns: ClassVar[tuple[str, ...]] = ()
    step_kinds: ClassVar[tuple[str, ...]] = ()
    solve_methods: ClassVar[tuple[str, ...]] = ()
    frame_entities: ClassVar[tuple[str, ...]] = ()
    documents: ClassVar[tuple[tuple[str, str], ...]] = ()
    world_coordinates: ClassVar[Any] = rr.ViewCoordinates.RIGHT_HAND_Z_UP
    world_title: ClassVar[str] = "Poses in the pattern frame (mm)"

    def __init__(self, store: StoreView) -> None:
        self.store = store

    def log_static(self, rec: rr.RecordingStream) -> None:
        """The pattern (or scene) model in the world frame, static."""

    def log_results(self, rec: rr.RecordingStream) -> None:
        """The solve's results (static documents and scalars, series on their timelines)."""

    def log_camera(self, rec: rr.RecordingStream, item: ViewItem | None) -> None:
        """``world/cam`` for the current frame (nothing by default)."""

    def has_features(self, features: dict[str, Any] | None) -> bool:
        """The frame's features show the pattern."""
        return bool(features and features.get("ok"))

    def log_frame(
        self,
        rec: rr.RecordingStream,
        record: FrameRecord,
        features: dict[str, Any] | None,
        item: ViewItem | None,
    ) -> None:
        """The overlays of one frame below ``world/cam/image`` (every entity of ``frame_entities``)."""

    def clear_frame(self, rec: rr.RecordingStream) -> None:
        """Clear this recorder's overlays (on frames another recorder draws)."""
        for e in self.frame_entities:
            rec.log(f"{IMAGE}/{e}", rr.Clear(recursive=False))


class CameraResultRecorder(PatternRecorder):
    """A camera calibration result (K, distortion, a pose per view): ``results/camera`` and
    ``results/intrinsics/*``, the RMS per iteration, one frustum per solved view under
    ``world/views`` and the current frame's camera at ``world/cam``."""

    documents = (("results/camera", "Camera"),)

    @property
    def frustum_mm(self) -> float:
        """Depth at which the frustums' image planes are drawn (about the pattern's size)."""
        return 80.0

    @property
    def _camera(self) -> tuple[np.ndarray, tuple[int, int]] | None:
        cal = self.store.calibration
        if not cal or cal.get("K") is None or cal.get("image_size") is None:
            return None
        return np.asarray(cal["K"], float).reshape(3, 3), tuple(cal["image_size"])

    def log_results(self, rec: rr.RecordingStream) -> None:
        from .results import log_camera_results

        cal = self.store.calibration
        cam = self._camera
        if cal is None or cam is None:
            return
        log_camera_results(rec, cal, self.store.truth)
        K, size = cam
        for file, item in self.store.by_file.items():
            if item.pose is None:
                continue
            R, t = _pose(item.pose)
            log_view_pose(
                rec,
                f"world/views/{Path(file).stem}",
                R,
                t,
                K,
                size,
                frustum_mm=self.frustum_mm,
                color=USED_VIEW_COLOR if item.view.get("used") else DROPPED_VIEW_COLOR,
                static=True,
            )

    def log_camera(self, rec: rr.RecordingStream, item: ViewItem | None) -> None:
        cam = self._camera
        if item is not None and item.pose is not None and cam is not None:
            R, t = _pose(item.pose)
            log_view_pose(rec, "world/cam", R, t, cam[0], cam[1], frustum_mm=self.frustum_mm)
        else:
            rec.log("world/cam", rr.Clear(recursive=False))  # no pose for this frame: no stale frustum


def _pose(pose: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """``{rvec, t_mm}`` -> ``(R, t)``."""
    from ..geometry.rotations import R_from_rvec

    return R_from_rvec(np.asarray(pose["rvec"], float)), np.asarray(pose["t_mm"], float)


# ---------------------------------------------------------------------------------------------
# The registry

_REGISTRY: dict[str, type[PatternRecorder]] = {}


def register(cls: type[PatternRecorder]) -> type[PatternRecorder]:
    """Class decorator: add a recorder to the registry under ``cls.name``."""
    if not cls.name or cls.name in _REGISTRY:
        raise ValueError(f"recorder name {cls.name!r} is empty or taken")
    _REGISTRY[cls.name] = cls
    return cls


def registered() -> dict[str, type[PatternRecorder]]:
    """name -> recorder class, in registration order."""
    return dict(_REGISTRY)


def _find(attr: str, value: str) -> type[PatternRecorder] | None:
    return next((c for c in _REGISTRY.values() if value in getattr(c, attr)), None)


def recorder_for_pattern(pattern: str) -> type[PatternRecorder] | None:
    """The recorder of a ``capture_views`` ``pattern``, or None."""
    return _find("capture_patterns", pattern)


def recorder_for_method(method: str) -> type[PatternRecorder] | None:
    """The recorder of a ``solve`` ``method`` (``calibration.json`` ``method``), or None."""
    return _find("solve_methods", method)


@dataclass
class RecorderSet:
    """The recorders of one session: ``frames`` (step id -> recorder of its frames, None: frames
    only), ``result`` (the recorder of the results, None if there are none it knows) and
    ``notes`` (why some frames or results are drawn without overlays, for the log)."""

    frames: dict[str, PatternRecorder | None]
    result: PatternRecorder | None
    notes: list[str] = field(default_factory=list)
    _fallback: PatternRecorder | None = None

    def for_frame(self, record: FrameRecord) -> PatternRecorder | None:
        """The recorder drawing ``record`` (its step's; else the result's, for stores without a
        readable recipe, if it draws frames)."""
        if record.step in self.frames:
            return self.frames[record.step]
        return self._fallback

    def all(self) -> list[PatternRecorder]:
        """Every distinct recorder in use."""
        out: list[PatternRecorder] = []
        for r in [*self.frames.values(), self.result, self._fallback]:
            if r is not None and all(r is not o for o in out):
                out.append(r)
        return out


def choose_recorders(store: StoreView) -> RecorderSet:
    """Pick the recorders of ``store`` from its recipe and results (see the module docstring)."""
    instances: dict[str, PatternRecorder] = {}
    notes: list[str] = []

    def get(cls: type[PatternRecorder] | None) -> PatternRecorder | None:
        if cls is None:
            return None
        if cls.name not in instances:
            instances[cls.name] = cls(store)
        return instances[cls.name]

    steps = store.recipe_steps()
    frames: dict[str, PatternRecorder | None] = {}
    for st in steps:
        sid, kind = str(st.get("id", "")), str(st.get("kind", ""))
        if kind == "capture_views":
            pattern = str(st.get("pattern", "dodecagon"))  # the schema's default
            cls = recorder_for_pattern(pattern)
            if cls is None:
                notes.append(f"no recorder for the pattern {pattern!r}: the frames of {sid} have no overlays")
            frames[sid] = get(cls)
        elif (cls := _find("step_kinds", kind)) is not None:
            frames[sid] = get(cls)
    method = (store.calibration or {}).get("method")
    if method is None:
        method = next((str(s.get("method")) for s in steps if s.get("kind") == "solve"), None)
    result = None
    if method is not None:
        result = get(recorder_for_method(str(method)))
        if result is None:
            notes.append(f"no recorder for the results of the method {method!r}: they are not drawn")
    fallback = result if result is not None and (result.capture_patterns or result.step_kinds) else None
    if not steps and fallback is None:
        notes.append("the session's recipe does not say which pattern it holds: frames without overlays")
    return RecorderSet(frames, result, notes, fallback)
