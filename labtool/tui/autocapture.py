"""When to capture a view by itself in a manual capture step (no Textual import).

:class:`AutoCapture` is fed the live preview's detections while a capture prompt waits. It says
"capture" once the pattern is tilted enough, in a pose not captured yet, and held still for a
few frames; otherwise it gives the operator a hint saying what is missing.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .views import ApparentPose, apparent_pose, is_new_pose, is_steady

AUTO_MIN_TILT_DEG = 15.0
"""Auto-capture waits for at least this apparent tilt (a fronto-parallel view adds little)."""


@dataclass(frozen=True)
class Judgement:
    """``capture``: capture now; ``ready``: steady in a new pose (captured if auto is on);
    ``hint``: what the operator should do."""

    capture: bool
    ready: bool
    hint: str


@dataclass
class AutoCapture:
    """Steadiness over the last ``frames`` detections within ``tolerance_px``."""

    frames: int = 3
    tolerance_px: float = 1.0
    history: list[np.ndarray] = field(default_factory=list)

    def reset(self) -> None:
        self.history.clear()

    def judge(
        self,
        vertices: np.ndarray | None,
        seen: Sequence[ApparentPose],
        image_size: tuple[int, int],
        *,
        auto: bool,
    ) -> Judgement:
        """Judge one live detection (``vertices`` (N, 2) px, or None when the pattern was not
        found) against the poses ``seen`` already captured."""
        if vertices is None or len(vertices) == 0:
            self.reset()
            return Judgement(False, False, "No pattern in view: show the whole dodecagon to the camera.")
        self.history.append(np.asarray(vertices, float))
        del self.history[: -max(self.frames, 5)]
        pose = apparent_pose(vertices)
        if pose.tilt_deg < AUTO_MIN_TILT_DEG:
            return Judgement(
                False,
                False,
                f"Tilt the pattern more (now ≈ {pose.tilt_deg:.0f}°, auto-capture needs "
                f"{AUTO_MIN_TILT_DEG:.0f}°; c captures anyway).",
            )
        if not is_new_pose(pose, seen, image_size):
            return Judgement(
                False, False, "This pose is already covered: move or tilt the pattern (c captures anyway)."
            )
        if not is_steady(self.history, self.tolerance_px, self.frames):
            return Judgement(False, False, "New pose: hold the pattern still ...")
        if auto:
            return Judgement(True, True, "capturing ...")
        return Judgement(
            False, True, "Steady, new pose: press c to capture (auto-capture is off; a turns it on)."
        )
