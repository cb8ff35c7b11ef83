"""The camera preview: the latest frame drawn with half-block characters (two pixels per cell,
upper one as the foreground colour of ``▀``, lower one as the background), the detected polygon
overlaid, and a one-line verdict under it.

Half-blocks work in any terminal with colour, over SSH and in tmux; Textual downgrades the
colours on 256- or 16-colour terminals. (Sixel or kitty graphics would give more detail; they are
not used, so nothing depends on the terminal supporting them.)
"""

from __future__ import annotations

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip
from textual.widget import Widget

from ..messages import PreviewData
from ..views import apparent_pose

OK_RGB = (40, 220, 90)
VERTEX_RGB = (255, 200, 0)


class Preview(Widget):
    """Shows :class:`~labtool.tui.messages.PreviewData`; call :meth:`show` with each new frame."""

    DEFAULT_CSS = """
    Preview {
        width: 1fr;
        height: 1fr;
        min-height: 4;
    }
    """

    def __init__(self, *, name: str | None = None, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(name=name, id=id, classes=classes)
        self.data: PreviewData | None = None
        self._strips: list[Strip] | None = None
        self._strip_size: tuple[int, int] = (0, 0)
        self._styles: dict[tuple[int, int, int, int, int, int], Style] = {}

    def show(self, data: PreviewData) -> None:
        """Display a new frame."""
        self.data = data
        self._strips = None
        self.refresh()

    def clear(self) -> None:
        self.data = None
        self._strips = None
        self.refresh()

    @property
    def verdict(self) -> str:
        """The text verdict of the frame shown (also the last line of the widget)."""
        d = self.data
        if d is None:
            return "no frame yet"
        where = "live" if d.source == "live" else d.source
        if d.ok:
            pose = apparent_pose(d.vertices)
            n = len(d.vertices)
            return f"found: {n} {'vertices' if n == 12 else 'points'}, tilt ≈ {pose.tilt_deg:.0f}° ({where})"
        if not d.reason:
            return f"detecting ... ({where})"
        return f"rejected: {d.reason} ({where})"

    def on_resize(self) -> None:
        self._strips = None

    def render_line(self, y: int) -> Strip:
        width, height = self.size
        if self._strips is None or self._strip_size != (width, height):
            self._strips = self._render_strips(width, height)
            self._strip_size = (width, height)
        return self._strips[y] if 0 <= y < len(self._strips) else Strip.blank(width)

    # -- drawing ----------------------------------------------------------------------------
    def _render_strips(self, width: int, height: int) -> list[Strip]:
        if width <= 0 or height <= 0:
            return []
        rows = max(0, height - 1)
        strips: list[Strip] = []
        rgb = self._picture(width, rows) if self.data is not None and rows > 0 else None
        if rgb is None:
            strips = [Strip.blank(width) for _ in range(rows)]
        else:
            ph, pw = rgb.shape[:2]
            left = (width - pw) // 2
            top = (rows - ph // 2) // 2
            for r in range(rows):
                pr = r - top
                if 0 <= pr < ph // 2:
                    segs = [Segment(" " * left), *self._row(rgb[2 * pr], rgb[2 * pr + 1])]
                    strips.append(Strip(segs).adjust_cell_length(width))
                else:
                    strips.append(Strip.blank(width))
        strips.append(self._verdict_strip(width))
        return strips

    def _picture(self, cols: int, rows: int) -> np.ndarray | None:
        """The frame fitted into ``cols`` x ``2 rows`` pixels (aspect kept), RGB, overlay drawn."""
        import cv2

        d = self.data
        assert d is not None
        w, h = d.image_size
        scale = min(cols / w, 2 * rows / h)
        pw, ph = max(1, int(w * scale)), max(2, int(h * scale) // 2 * 2)
        small = cv2.resize(d.image, (pw, ph), interpolation=cv2.INTER_AREA)
        rgb = np.repeat(small[:, :, None], 3, axis=2)
        if d.ok and len(d.vertices):
            pts = np.round(np.asarray(d.vertices) * [pw / w, ph / h] - 0.5).astype(np.int32)
            cv2.polylines(rgb, [pts.reshape(-1, 1, 2)], True, OK_RGB, 1, lineType=cv2.LINE_8)
            for x, y in pts:
                if 0 <= x < pw and 0 <= y < ph:
                    rgb[y, x] = VERTEX_RGB
        return rgb

    def _row(self, upper: np.ndarray, lower: np.ndarray) -> list[Segment]:
        """Run-length encoded ``▀`` cells for one pair of pixel rows."""
        segs: list[Segment] = []
        run_key: tuple[int, int, int, int, int, int] | None = None
        run = 0
        for a, b in zip(upper.tolist(), lower.tolist(), strict=True):
            key = (a[0] & 0xFC, a[1] & 0xFC, a[2] & 0xFC, b[0] & 0xFC, b[1] & 0xFC, b[2] & 0xFC)
            if key == run_key:
                run += 1
                continue
            if run_key is not None:
                segs.append(Segment("▀" * run, self._style(run_key)))
            run_key, run = key, 1
        if run_key is not None:
            segs.append(Segment("▀" * run, self._style(run_key)))
        return segs

    def _style(self, key: tuple[int, int, int, int, int, int]) -> Style:
        style = self._styles.get(key)
        if style is None:
            fg = "#{:02x}{:02x}{:02x}".format(*key[:3])
            bg = "#{:02x}{:02x}{:02x}".format(*key[3:])
            style = self._styles[key] = Style(color=fg, bgcolor=bg)
        return style

    def _verdict_strip(self, width: int) -> Strip:
        d = self.data
        if d is None or not (d.ok or d.reason):
            style = Style(dim=True)
        else:
            style = Style(color="green" if d.ok else "red", bold=True)
        text = self.verdict
        return Strip([Segment(text[:width], style)]).adjust_cell_length(width)
