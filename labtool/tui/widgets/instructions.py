"""What the operator should do now: the current step's instruction, a hint line (keys to press)
and the last warning."""

from __future__ import annotations

from rich.text import Text
from textual.widgets import Static


class Instructions(Static):
    """Set :meth:`instruct`, :meth:`hint` and :meth:`warn`; each redraws the text."""

    DEFAULT_CSS = """
    Instructions {
        height: auto;
        max-height: 6;
        padding: 0 1;
    }
    """

    def __init__(self, text: str = "", **kwargs) -> None:
        super().__init__("", **kwargs)
        self.text = text
        self.hint_text = ""
        self.warning = ""

    def on_mount(self) -> None:
        self._redraw()

    def instruct(self, text: str) -> None:
        self.text = text
        self.warning = ""
        self._redraw()

    def hint(self, text: str) -> None:
        self.hint_text = text
        self._redraw()

    def warn(self, text: str) -> None:
        self.warning = text
        self._redraw()

    def _redraw(self) -> None:
        t = Text(self.text)
        if self.hint_text:
            t.append(("\n" if self.text else "") + self.hint_text, style="bold cyan")
        if self.warning:
            t.append(f"\nwarning: {self.warning}", style="yellow")
        self.update(t)
