"""The recipe's steps as a list, each with its state (pending, running, done, skipped, failed,
cancelled) and, for a step that did not finish, the reason."""

from __future__ import annotations

from dataclasses import dataclass

from rich.text import Text
from textual.widgets import Static

LEGEND = "✓ done  ▶ running  · pending  ↷ done earlier  ✗ failed  ■ stopped"

GLYPHS = {
    "pending": ("·", "dim"),
    "running": ("▶", "bold yellow"),
    "done": ("✓", "green"),
    "skipped": ("↷", "green"),
    "failed": ("✗", "bold red"),
    "cancelled": ("■", "bold magenta"),
}


@dataclass
class StepRow:
    """One step: ``id``, ``title``, ``kind``, ``state`` (a key of :data:`GLYPHS`), ``note``."""

    id: str
    title: str
    kind: str
    state: str = "pending"
    note: str = ""


class StepList(Static):
    """Renders :class:`StepRow` s; :meth:`set_state` updates one."""

    DEFAULT_CSS = """
    StepList {
        height: auto;
        padding: 0 1;
        text-wrap: nowrap;
        text-overflow: ellipsis;
    }
    """

    def __init__(self, rows: list[StepRow] | None = None, **kwargs) -> None:
        super().__init__("", **kwargs)
        self.rows: list[StepRow] = list(rows or [])

    def on_mount(self) -> None:
        self._redraw()

    def set_rows(self, rows: list[StepRow]) -> None:
        self.rows = list(rows)
        self._redraw()

    def set_state(self, step_id: str, state: str, note: str = "") -> None:
        for r in self.rows:
            if r.id == step_id:
                r.state, r.note = state, note
        self._redraw()

    def state_of(self, step_id: str) -> str:
        return next((r.state for r in self.rows if r.id == step_id), "pending")

    @property
    def current(self) -> StepRow | None:
        """The running step, else the first one not finished."""
        running = [r for r in self.rows if r.state == "running"]
        if running:
            return running[0]
        return next((r for r in self.rows if r.state not in ("done", "skipped")), None)

    def _redraw(self) -> None:
        t = Text(no_wrap=True, overflow="ellipsis")
        for i, r in enumerate(self.rows):
            glyph, style = GLYPHS.get(r.state, ("?", ""))
            if i:
                t.append("\n")
            t.append(f"{glyph} ", style=style)
            t.append(r.title or r.id, style="bold" if r.state == "running" else "")
            if r.state in ("failed", "cancelled") and r.note:
                t.append(f" ({r.state})", style=style)
        self.update(t)
