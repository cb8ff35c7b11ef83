"""Accepted and rejected views of the capture, with the reason of each rejection."""

from __future__ import annotations

from textual.widgets import DataTable


class ViewsTable(DataTable):
    """One row per captured view: number, verdict, apparent tilt, reason."""

    DEFAULT_CSS = """
    ViewsTable {
        height: 1fr;
        min-height: 3;
    }
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(cursor_type="row", zebra_stripes=False, **kwargs)
        self.verdicts: dict[int, tuple[bool, str]] = {}

    def on_mount(self) -> None:
        self.add_column("#", key="n", width=3)
        self.add_column("view", key="verdict", width=4)
        self.add_column("tilt", key="tilt", width=4)
        self.add_column("reason", key="reason")

    def set_view(self, index: int, ok: bool, *, tilt_deg: float | None = None, reason: str = "") -> None:
        """Add or replace the row of view ``index`` (0-based)."""
        self.verdicts[index] = (ok, reason)
        cells = (
            f"{index + 1}",
            "ok" if ok else "rej",
            "" if tilt_deg is None else f"{tilt_deg:.0f}°",
            reason,
        )
        key = str(index)
        if key in self.rows:
            for col, value in zip(("n", "verdict", "tilt", "reason"), cells, strict=True):
                self.update_cell(key, col, value)
        else:
            self.add_row(*cells, key=key)
            self.sort("n", key=lambda n: int(n))
            self.move_cursor(row=self.get_row_index(key))

    @property
    def accepted(self) -> int:
        return sum(1 for ok, _ in self.verdicts.values() if ok)

    @property
    def rejected(self) -> int:
        return sum(1 for ok, _ in self.verdicts.values() if not ok)
