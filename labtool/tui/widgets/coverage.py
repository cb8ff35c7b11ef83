"""The coverage map: where in the image the pattern has been seen (cells shaded by how many
accepted views covered them), and at which tilts (a histogram of apparent tilts and the
directions of the tilt axes)."""

from __future__ import annotations

import numpy as np
from rich.text import Text
from textual.widget import Widget

from ..views import ApparentPose, apparent_pose, coverage_grid, tilt_histogram

SHADES = "·░▒▓█"
AXIS_GLYPHS = "—\\|/"  # tilt axis direction in the image, binned by 45 degrees (image y is down)


class CoverageMap(Widget):
    """Accepted views by index: :meth:`add_view` (vertices in pixels of an image of
    ``image_size``), :meth:`remove_view` (a view rejected afterwards)."""

    DEFAULT_CSS = """
    CoverageMap {
        height: 1fr;
        min-height: 5;
        padding: 0 0;
    }
    """

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.image_size: tuple[int, int] = (4, 3)
        self.polygons: dict[int, np.ndarray] = {}
        self.view_poses: dict[int, ApparentPose] = {}
        self._cache: tuple[tuple, Text] | None = None

    @property
    def poses(self) -> list[ApparentPose]:
        return list(self.view_poses.values())

    def add_view(self, index: int, vertices: np.ndarray, image_size: tuple[int, int]) -> ApparentPose:
        """Record accepted view ``index``; returns its apparent pose."""
        v = np.asarray(vertices, float).reshape(-1, 2)
        pose = apparent_pose(v)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.polygons[index] = v
        self.view_poses[index] = pose
        self._changed()
        return pose

    def remove_view(self, index: int) -> None:
        self.polygons.pop(index, None)
        self.view_poses.pop(index, None)
        self._changed()

    def clear(self) -> None:
        self.polygons.clear()
        self.view_poses.clear()
        self._changed()

    def _changed(self) -> None:
        self._cache = None
        self.refresh()

    def summary_lines(self) -> tuple[str, str, str]:
        """The tilt histogram (two lines: bins, counts) and the tilt-axis directions."""
        h = tilt_histogram([p.tilt_deg for p in self.poses], (0, 20, 40, 60, 90))
        bins = "tilt°  <20 <40 <60 60+"
        counts = "views" + "".join(f"{n:>4}" for n in h)
        axes = [0, 0, 0, 0]
        for p in self.poses:
            if p.tilt_deg >= 10:
                axes[int(((p.axis_deg + 22.5) % 180) // 45)] += 1
        axis = "axis  " + " ".join(f"{g}{n}" for g, n in zip(AXIS_GLYPHS, axes, strict=True))
        return bins, counts, axis

    def render(self) -> Text:
        width, height = self.size
        key = (width, height, tuple(sorted(self.polygons)), self.image_size)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        text = self._draw(width, height)
        self._cache = (key, text)
        return text

    def _draw(self, width: int, height: int) -> Text:
        t = Text(no_wrap=True, overflow="crop")
        w, h = self.image_size
        rows = max(1, min(height - 3, round(width * h / w / 2)))
        grid = coverage_grid(list(self.polygons.values()), self.image_size, width, rows)
        for r in range(rows):
            for n in grid[r]:
                k = min(int(n), len(SHADES) - 1)
                t.append(SHADES[k], style="cyan" if k else "dim")
            t.append("\n")
        t.append("\n".join(self.summary_lines()), style="")
        return t
