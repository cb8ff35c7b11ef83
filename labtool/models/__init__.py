"""Camera (and later projector, catadioptric) models and their serialisation."""

from .camera import CameraModel, distort_normalised, undistort_normalised

__all__ = ["CameraModel", "distort_normalised", "undistort_normalised"]
