"""Textual messages that carry engine events and worker results up to the run screen.

Every message here may be posted from a worker thread (``post_message`` is thread-safe). The
high-rate ones, :class:`EngineProgress` and :class:`PreviewFrame`, implement ``can_replace``: when
several are queued, Textual drops the older ones, so a fast camera or a chatty solver cannot back
up the queue. (Textual calls ``older.can_replace(newer)`` and keeps ``newer`` when it is True.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from textual.message import Message

from ..recipe import events as ev
from .answerer import PendingAnswer


class EngineEvent(Message):
    """Any engine event other than progress, in the order the engine emitted it."""

    def __init__(self, event: ev.Event) -> None:
        super().__init__()
        self.event = event


class EngineProgress(Message):
    """A :class:`~labtool.recipe.events.Progress` event; a newer one of the same step replaces it."""

    def __init__(self, event: ev.Progress) -> None:
        super().__init__()
        self.event = event

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, EngineProgress) and message.event.step == self.event.step


class PromptRequest(Message):
    """The engine thread waits for the operator's answer to ``pending.prompt``."""

    def __init__(self, pending: PendingAnswer) -> None:
        super().__init__()
        self.pending = pending


class DevicesReady(Message):
    """The run's devices are open (a ``devices.factory.DeviceSet``): the rig can be stopped,
    jogged, and the camera previewed."""

    def __init__(self, devices: Any) -> None:
        super().__init__()
        self.devices = devices


class RunFinished(Message):
    """The run's worker ended: ``outcome`` (a :class:`labtool.runner.RunOutcome`) or, if the
    worker itself failed, ``error`` (an operator-level sentence)."""

    def __init__(self, outcome: Any = None, error: str = "") -> None:
        super().__init__()
        self.outcome = outcome
        self.error = error


@dataclass
class PreviewData:
    """One frame for the preview: ``image`` a small (h, w) uint8 grey copy, ``image_size`` the
    full frame's (width, height), the detection (``vertices`` (N, 2) px in full-frame pixels,
    ``ok``, ``reason``) and where it came from (``source``: ``live`` or ``view N``; ``index`` the
    0-based view index of a captured frame)."""

    image: np.ndarray
    image_size: tuple[int, int]
    ok: bool
    reason: str = ""
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    source: str = "live"
    index: int | None = None


class PreviewFrame(Message):
    """A new preview frame; a newer one replaces it in the queue."""

    def __init__(self, data: PreviewData) -> None:
        super().__init__()
        self.data = data

    def can_replace(self, message: Message) -> bool:
        return isinstance(message, PreviewFrame)


class PreviewFailed(Message):
    """The live preview could not grab a frame (an operator-level sentence)."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.text = text


class JogDone(Message):
    """A jog of the rig ended: the position reached, or an operator-level error."""

    def __init__(self, position: dict[str, float] | None, error: str = "") -> None:
        super().__init__()
        self.position = position
        self.error = error
