"""Printable calibration patterns as data (:class:`Layout`), shared by writers and the sim."""

from .circles import (
    concentric_display_image,
    concentric_display_layout,
    concentric_layout,
    edge_circles,
    intersecting_circles_layout,
)
from .dodecagon import N_SIDES, dodecagon_layout, regular_polygon_vertices
from .layout import PAPER_SIZES_MM, Disc, Layout, Polygon, Text

__all__ = [
    "N_SIDES",
    "PAPER_SIZES_MM",
    "Disc",
    "Layout",
    "Polygon",
    "Text",
    "concentric_display_image",
    "concentric_display_layout",
    "concentric_layout",
    "dodecagon_layout",
    "edge_circles",
    "intersecting_circles_layout",
    "regular_polygon_vertices",
]
