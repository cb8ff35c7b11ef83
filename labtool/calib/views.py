"""Per-view observations of a planar calibration target and the audit of each view."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class PolygonView:
    """What one image shows of a regular polygon target.

    name: a label for reports (usually the image file name).
    vertices: (n, 2) px, cyclic, in the detector's order (docs/conventions.md).
    edge_points: per side k (vertex k to k+1), sub-pixel edge points (M_k, 2) px; may be empty.
    """

    name: str
    vertices: np.ndarray
    edge_points: list[np.ndarray] = field(default_factory=list)


@dataclass
class ViewReport:
    """The audit of one view: used or not, why, and its residual after calibration (px)."""

    name: str
    used: bool
    reason: str = ""
    rms_px: float | None = None
    n_points: int = 0
    tilt_deg: float | None = None

    def to_dict(self) -> dict:
        return {
            "file": self.name,
            "used": self.used,
            "reason": self.reason,
            "rms_px": self.rms_px,
            "n_points": self.n_points,
            "tilt_deg": self.tilt_deg,
        }
