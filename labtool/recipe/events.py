"""The documents a recipe run emits. Every frontend (TUI, headless printer, recorder) subscribes
to the same stream, so a recipe gives the same result from any face.

Events are frozen dataclasses; each carries ``uid``, ``time`` (Unix s) and ``run_uid``, and
``to_dict()`` gives a JSON-ready form with its ``event`` name. Version: ``EVENTS_VERSION``.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

EVENTS_VERSION = 1


def _uid() -> str:
    return uuid.uuid4().hex[:12]


@dataclass(frozen=True, kw_only=True)
class Event:
    """Base of all events."""

    name: ClassVar[str] = "event"
    run_uid: str
    uid: str = field(default_factory=_uid)
    time: float = field(default_factory=time.time)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["event"] = self.name
        return d


@dataclass(frozen=True, kw_only=True)
class RunStart(Event):
    """A run began: recipe, device profile, session folder, seed, package versions, resumed?"""

    name: ClassVar[str] = "run_start"
    recipe: str
    profile: str
    session: str
    seed: int
    steps: tuple[str, ...]
    versions: dict[str, str] = field(default_factory=dict)
    resumed: bool = False


@dataclass(frozen=True, kw_only=True)
class StepStart(Event):
    name: ClassVar[str] = "step_start"
    step: str
    kind: str
    title: str
    index: int
    skipped: bool = False  # already done in an earlier run (resume)


@dataclass(frozen=True, kw_only=True)
class StepStop(Event):
    name: ClassVar[str] = "step_stop"
    step: str
    status: str  # "done", "skipped", "failed", "cancelled"
    reason: str = ""


@dataclass(frozen=True, kw_only=True)
class Instruction(Event):
    """Something the operator should do now."""

    name: ClassVar[str] = "instruction"
    step: str
    text: str


@dataclass(frozen=True, kw_only=True)
class Prompt(Event):
    """A question the frontend must answer. ``key`` is unique within the step; ``kind`` is
    ``float``, ``bool``, ``int``, ``str`` or ``action`` (press to go on); ``default`` may be None."""

    name: ClassVar[str] = "prompt"
    step: str
    key: str
    text: str
    kind: str
    default: Any = None
    minimum: float | None = None
    maximum: float | None = None


@dataclass(frozen=True, kw_only=True)
class Answer(Event):
    name: ClassVar[str] = "answer"
    step: str
    key: str
    value: Any
    source: str  # "operator", "answers-file", "default"


@dataclass(frozen=True, kw_only=True)
class FrameCaptured(Event):
    """A frame was written to the session store (``path``) before anything else touched it."""

    name: ClassVar[str] = "frame_captured"
    step: str
    index: int
    count: int
    path: str
    rig: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class FeaturesFound(Event):
    """The pattern was found in a frame: ``points`` (N, 2) px as nested lists."""

    name: ClassVar[str] = "features_found"
    step: str
    index: int
    points: list
    n_edge_points: int = 0


@dataclass(frozen=True, kw_only=True)
class ViewRejected(Event):
    name: ClassVar[str] = "view_rejected"
    step: str
    index: int
    reason: str


@dataclass(frozen=True, kw_only=True)
class Progress(Event):
    """``fraction`` in [0, 1] of the current step, ``eta_s`` (None when unknown), a message."""

    name: ClassVar[str] = "progress"
    step: str
    fraction: float
    message: str = ""
    eta_s: float | None = None


@dataclass(frozen=True, kw_only=True)
class Result(Event):
    """A step's result (JSON-ready ``data``), e.g. the camera model of a solve."""

    name: ClassVar[str] = "result"
    step: str
    data: dict[str, Any]


@dataclass(frozen=True, kw_only=True)
class Warning(Event):
    name: ClassVar[str] = "warning"
    step: str
    text: str


@dataclass(frozen=True, kw_only=True)
class Error(Event):
    """An operator-level error message (the run may still be resumable)."""

    name: ClassVar[str] = "error"
    step: str
    text: str
    error_type: str


@dataclass(frozen=True, kw_only=True)
class RunStop(Event):
    """The run ended: ``exit_status`` ``success``, ``abort`` (cancelled) or ``fail``."""

    name: ClassVar[str] = "run_stop"
    exit_status: str
    reason: str = ""
    session: str = ""
