"""The residual-direction plot: the image divided into cells, each showing an arrow in the
direction of the mean vertex residual (projected minus observed) of the views' vertices that
fell in it, coloured by its length relative to the longest. A systematic swirl or a radial
pattern means the distortion model does not fit; random directions are noise.

On a wide widget the grid is :data:`MAX_COLS` cells wide (so cells hold several vertices even on
a large terminal), each cell drawn as its arrow centred in its share of the width; a narrow one
has one cell per character.
"""

from __future__ import annotations

import numpy as np
from rich.text import Text
from textual.widget import Widget

from ..views import arrow, residual_field

MAX_COLS = 24


class ResidualPlot(Widget):
    """Set the data with :meth:`set_residuals`."""

    DEFAULT_CSS = """
    ResidualPlot {
        height: 1fr;
        min-height: 4;
        padding: 0 1;
    }
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.image_size: tuple[int, int] = (4, 3)
        self.positions = np.zeros((0, 2))
        self.residuals = np.zeros((0, 2))

    def set_residuals(
        self, positions: np.ndarray, residuals: np.ndarray, image_size: tuple[int, int]
    ) -> None:
        """``positions`` (M, 2) px where the residuals (M, 2) px were measured, in an image of
        ``image_size`` (width, height)."""
        self.positions = np.asarray(positions, float).reshape(-1, 2)
        self.residuals = np.asarray(residuals, float).reshape(-1, 2)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.refresh()

    def grid_shape(self, width: int, height: int) -> tuple[int, int]:
        """``(cols, rows)`` of the cell grid for a widget of ``width`` x ``height`` characters."""
        w, h = self.image_size
        cols = max(1, width if width < 2 * MAX_COLS else MAX_COLS)
        rows = max(1, min(height - 1, round(cols * h / w)))
        return cols, rows

    def render(self) -> Text:
        width, height = self.size
        t = Text(no_wrap=True, overflow="crop")
        if len(self.positions) == 0:
            t.append("no residuals (the solve has not run, or kept no view)", style="dim")
            return t
        cols, rows = self.grid_shape(width, height)
        mean, count = residual_field(self.positions, self.residuals, self.image_size, cols, rows)
        mag = np.linalg.norm(mean, axis=2)
        top = float(mag[count > 0].max()) if (count > 0).any() else 0.0
        edges = np.round(np.linspace(0, width, cols + 1)).astype(int)
        for r in range(rows):
            for c in range(cols):
                span = int(edges[c + 1] - edges[c])
                left = (span - 1) // 2
                if count[r, c] == 0:
                    t.append(" " * left + "·" + " " * (span - left - 1), style="dim")
                    continue
                rel = mag[r, c] / top if top > 0 else 0.0
                style = "green" if rel < 0.4 else ("yellow" if rel < 0.75 else "bold red")
                t.append(" " * left)
                t.append(arrow(*mean[r, c]), style=style)
                t.append(" " * (span - left - 1))
            t.append("\n")
        t.append(f"longest arrow {top:.3f} px", style="dim")
        return t
