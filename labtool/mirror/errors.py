"""Typed errors of the annular-mirror display calibration (spec display-mirror-calibration §6).

All are :class:`labtool.errors.CalibrationError` (CLI exit code 3): the frames were readable but
do not determine the display pose. Each carries ``advice`` for the operator.
"""

from __future__ import annotations

from ..errors import CalibrationError, ConvergenceError, DegenerateInputError


class MirrorCalibrationError(CalibrationError):
    """Root of the display-mirror calibration errors."""


class MirrorNotFound(MirrorCalibrationError):
    """No annular mirror (a dark elliptical ring with an elliptical hole) in the black frame."""


class NotAnEllipse(MirrorCalibrationError, DegenerateInputError):
    """A rim conic is not a real ellipse, or its viewing cone has the wrong signature (spec §5.2)."""


class RimOccluded(MirrorCalibrationError):
    """A rim is open: cut by the image border, occluded, or its edge is missing over an arc."""


class RimMismatch(MirrorCalibrationError):
    """The outer and inner rim ellipses are not nested or their centres are too far apart."""


class LinesNotFound(MirrorCalibrationError):
    """Fewer than two straight printed lines were found on the board around the mirror."""


class BadLines(MirrorCalibrationError, DegenerateInputError):
    """A line is degenerate for the test: parallel to another line in the image, or its plane of
    sight is parallel to the mirror plane."""


class LinesNotOrthogonal(MirrorCalibrationError):
    """Neither mirror-plane candidate makes the lines orthogonal (kappa_min > tau_orth)."""


class AmbiguityUnresolved(MirrorCalibrationError):
    """Both mirror-plane candidates make the lines orthogonal (the blind orientation, spec §6)."""


class RefinementFailed(MirrorCalibrationError, ConvergenceError):
    """The rim refinement diverged: residual above 2 px or the normal moved more than 10 degrees."""


class PoseAngleTooLarge(MirrorCalibrationError):
    """The angle between the mirror normal and the optical axis exceeds the limit (60 degrees)."""


class DisplayNotVisible(MirrorCalibrationError):
    """The display's reflection does not show in the mirror: no Gray-code contrast in the annulus."""


class InsufficientCorrespondences(MirrorCalibrationError):
    """Too few decoded display pixels, or their spread is degenerate (nearly collinear)."""


class PnPFailed(MirrorCalibrationError):
    """The pose of the virtual display could not be computed from the correspondences."""


class InconsistentGeometry(MirrorCalibrationError):
    """A consistency check of the reflection failed (a handedness or sign error, spec §5.7)."""
