"""Printable calibration patterns as data (:class:`Layout`), shared by writers and the sim."""

from .dodecagon import N_SIDES, dodecagon_layout, regular_polygon_vertices
from .layout import PAPER_SIZES_MM, Disc, Layout, Polygon, Text

__all__ = [
    "N_SIDES",
    "PAPER_SIZES_MM",
    "Disc",
    "Layout",
    "Polygon",
    "Text",
    "dodecagon_layout",
    "regular_polygon_vertices",
]
