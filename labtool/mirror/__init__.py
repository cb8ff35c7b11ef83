"""Display-camera extrinsics through an annular planar mirror (Fu, Zhao, Xia & Liu).

    >>> from labtool.mirror import solve_display_pose, check_mirror_placement   # doctest: +SKIP

Modules: :mod:`~labtool.mirror.annular` (frames to pose), :mod:`~labtool.mirror.solve`
(features to pose), :mod:`~labtool.mirror.plane` (mirror plane), :mod:`~labtool.mirror.pnp`
(virtual display and reflection), :mod:`~labtool.mirror.rims` and :mod:`~labtool.mirror.lines`
(feature detection), :mod:`~labtool.mirror.response` (the camera response from the frame set),
:mod:`~labtool.mirror.errors`.
"""

from .annular import PlacementCheck, check_mirror_placement, solve_display_pose
from .errors import (
    AmbiguityUnresolved,
    BadLines,
    DisplayNotVisible,
    InconsistentGeometry,
    InsufficientCorrespondences,
    LinesNotFound,
    LinesNotOrthogonal,
    MirrorCalibrationError,
    MirrorNotFound,
    NotAnEllipse,
    PnPFailed,
    PoseAngleTooLarge,
    RefinementFailed,
    RimMismatch,
    RimOccluded,
)
from .solve import DisplayMirrorResult, MirrorPlane, SolveOptions, estimate_mirror_plane, solve_from_features

__all__ = [
    "AmbiguityUnresolved",
    "BadLines",
    "DisplayMirrorResult",
    "DisplayNotVisible",
    "InconsistentGeometry",
    "InsufficientCorrespondences",
    "LinesNotFound",
    "LinesNotOrthogonal",
    "MirrorCalibrationError",
    "MirrorNotFound",
    "MirrorPlane",
    "NotAnEllipse",
    "PlacementCheck",
    "PnPFailed",
    "PoseAngleTooLarge",
    "RefinementFailed",
    "RimMismatch",
    "RimOccluded",
    "SolveOptions",
    "check_mirror_placement",
    "estimate_mirror_plane",
    "solve_display_pose",
    "solve_from_features",
]
