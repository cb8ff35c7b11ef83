"""Per-view residuals of a calibration as a sortable table, the worst views first: views the
solve dropped (with the reason) at the top, then by RMS, largest first. Click a column header
(or use :meth:`sort_by`) to sort by that column; again to reverse."""

from __future__ import annotations

import math
from typing import Any

from textual.widgets import DataTable

COLUMNS = (("view", "view"), ("used", "used"), ("tilt", "tilt°"), ("rms", "rms px"), ("reason", "reason"))


def worst_first_key(row: dict[str, Any]) -> tuple:
    """Unused views first, then the largest RMS (views without an RMS last)."""
    rms = row.get("rms_px")
    has = rms is not None and math.isfinite(rms)
    return (bool(row.get("used")), not has, -(rms if has else 0.0), str(row.get("file")))


class ResidualTable(DataTable):
    """Rows from ``calibration.json``'s ``views``; :meth:`set_views` fills it worst first."""

    DEFAULT_CSS = """
    ResidualTable {
        height: 1fr;
        min-height: 4;
    }
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(cursor_type="row", **kwargs)
        self.views: list[dict[str, Any]] = []
        self.sort_column = "worst"
        self.sort_reverse = False

    def on_mount(self) -> None:
        for key, label in COLUMNS:
            self.add_column(label, key=key)

    def set_views(self, views: list[dict[str, Any]]) -> None:
        self.views = [dict(v) for v in views]
        self.clear()
        for v in sorted(self.views, key=worst_first_key):
            rms = v.get("rms_px")
            tilt = v.get("tilt_deg")
            self.add_row(
                str(v.get("file", "")),
                "yes" if v.get("used") else "no",
                "" if tilt is None else f"{tilt:.0f}",
                "" if rms is None else f"{rms:.3f}",
                str(v.get("reason") or ""),
                key=str(v.get("file", "")),
            )
        self.sort_column, self.sort_reverse = "worst", False

    def sort_by(self, column: str) -> None:
        """Sort by ``column`` (a key of :data:`COLUMNS` or ``worst``); the same column again
        reverses the order."""
        self.sort_reverse = not self.sort_reverse if column == self.sort_column else column == "rms"
        self.sort_column = column
        by_file = {str(v.get("file", "")): v for v in self.views}
        if column == "worst":
            self.sort(key=lambda cells: worst_first_key(by_file[cells[0]]), reverse=self.sort_reverse)
            return

        def value(cells: tuple) -> tuple:
            v = by_file[cells[0]]
            raw = {"view": v.get("file"), "used": v.get("used"), "tilt": v.get("tilt_deg"),
                   "rms": v.get("rms_px"), "reason": v.get("reason") or ""}[column]  # fmt: skip
            return (raw is None, raw if raw is not None else 0)

        self.sort(key=value, reverse=self.sort_reverse)

    def on_data_table_header_selected(self, event: DataTable.HeaderSelected) -> None:
        event.stop()
        self.sort_by(str(event.column_key.value))

    def first_file(self) -> str:
        """The file of the row shown first (the worst view after :meth:`set_views`)."""
        if not self.row_count:
            return ""
        return str(self.get_row_at(0)[0])
