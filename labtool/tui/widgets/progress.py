"""Progress of the current step: a bar, the percentage, the engine's ETA and its message."""

from __future__ import annotations

from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Label, ProgressBar


def format_eta(eta_s: float | None) -> str:
    """``ETA 12 s`` / ``ETA 3 min``; empty when unknown."""
    if eta_s is None or eta_s < 0:
        return ""
    if eta_s < 90:
        return f"ETA {eta_s:.0f} s"
    return f"ETA {eta_s / 60:.0f} min"


class StepProgress(Horizontal):
    """``[bar] 45%  ETA 12 s  view 5/12``; :meth:`update_progress` from engine Progress events."""

    DEFAULT_CSS = """
    StepProgress {
        height: 1;
        padding: 0 1;
    }
    StepProgress ProgressBar {
        width: auto;
    }
    StepProgress ProgressBar Bar {
        width: 20;
    }
    StepProgress #progress-text {
        width: 1fr;
        padding: 0 0 0 1;
        text-wrap: nowrap;
        text-overflow: ellipsis;
    }
    """

    def compose(self) -> ComposeResult:
        yield ProgressBar(total=1.0, show_eta=False, id="progress-bar")
        yield Label("", id="progress-text")

    def update_progress(self, fraction: float, message: str = "", eta_s: float | None = None) -> None:
        self.query_one(ProgressBar).update(total=1.0, progress=max(0.0, min(1.0, fraction)))
        parts = [p for p in (format_eta(eta_s), message) if p]
        self.query_one("#progress-text", Label).update("  ".join(parts))

    def reset(self, message: str = "") -> None:
        self.update_progress(0.0, message)

    @property
    def fraction(self) -> float:
        return float(self.query_one(ProgressBar).progress)

    @property
    def text(self) -> str:
        return str(self.query_one("#progress-text", Label).content)
