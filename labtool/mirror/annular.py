"""Display-camera extrinsics through an annular planar mirror, from captured frames.

After Fu, Zhao, Xia & Liu (spec display-mirror-calibration): a camera that cannot see a display
is calibrated against it through a planar annular mirror (a hard-disk platter) of known radii
lying on a board with two orthogonal printed lines.

- :func:`check_mirror_placement`: the live check while placing the mirror (rims, lines, pose
  angle; not ok past 60 degrees).
- :func:`solve_display_pose`: the whole calibration from the frame set (black, white, Gray-code
  column then row bits each followed by its inverse; :mod:`labtool.structured.graycode`). The
  camera's response exponent is estimated from the frame set itself
  (:func:`labtool.mirror.response.estimate_response_from_frames`) and the mirror rims are
  located in linear light; the Gray-code bits (a pattern against its inverse) and the printed
  lines' centres (symmetric strokes) do not move under a monotonic response.

Result: ``X_cam = R X_display + T`` (mm); the display frame has its origin at the top-left
pixel, x along the columns, y along the rows, pixel (m, n) at (m p, n p, 0), 0-based.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..detect.polygon import to_grey
from ..errors import InputError
from ..models.camera import CameraModel
from ..structured import graycode
from .errors import DisplayNotVisible, InsufficientCorrespondences, MirrorCalibrationError
from .lines import BoardLine, detect_lines
from .response import estimate_response_from_frames
from .rims import RimDetection, annulus_mask, detect_rims
from .solve import DisplayMirrorResult, MirrorPlane, SolveOptions, estimate_mirror_plane, solve_from_features


@dataclass
class PlacementCheck:
    """Outcome of :func:`check_mirror_placement`.

    ok: the placement can be used; reason: why not (one operator sentence, empty when ok).
    pose_angle_deg: the mirror's angle to the optical axis (NaN if not measured).
    rims: the detected rims (None if not found); lines: the detected board lines.
    plane: the estimated mirror plane (None if not determined).
    """

    ok: bool
    reason: str = ""
    pose_angle_deg: float = float("nan")
    rims: RimDetection | None = None
    lines: list[BoardLine] = field(default_factory=list)
    plane: MirrorPlane | None = None

    def __bool__(self) -> bool:
        return self.ok


def _check_image(camera: CameraModel, image: np.ndarray) -> np.ndarray:
    grey = to_grey(image)
    if (grey.shape[1], grey.shape[0]) != tuple(camera.image_size):
        raise InputError(
            f"the frame is {grey.shape[1]}x{grey.shape[0]} px but the camera model is "
            f"{camera.image_size[0]}x{camera.image_size[1]}",
            advice="use the camera model calibrated at this resolution",
        )
    return grey


def check_mirror_placement(
    image: np.ndarray,
    camera: CameraModel,
    radii: tuple[float, float],
    options: SolveOptions = SolveOptions(),
    *,
    response_gamma: float = 1.0,
) -> PlacementCheck:
    """Check a live frame (display black) while the operator places the mirror.

    Detects both rims and the board lines, solves and disambiguates the mirror plane and
    measures the pose angle. Never raises a calibration error: a problem comes back as
    ``ok=False`` with the error's message as ``reason`` (so a live view can show it), as does a
    pose angle above ``options.max_pose_angle_deg``. ``response_gamma``: the camera's response
    exponent if known (a single black frame does not fix it; the rims of an sRGB camera then
    come out about 0.6 px towards the mirror, which tilts the normal by 0.05-0.2 degree).
    """
    grey = _check_image(camera, image)
    rims = None
    lines: list[BoardLine] = []
    try:
        rims = detect_rims(grey, camera, response_gamma=response_gamma)
        lines = detect_lines(grey, rims, camera)
        plane = estimate_mirror_plane(
            camera,
            rims.outer.points,
            rims.inner.points,
            [ln.points for ln in lines],
            radii,
            replace(options, max_pose_angle_deg=180.0),
        )
    except MirrorCalibrationError as err:
        return PlacementCheck(False, str(err), rims=rims, lines=lines)
    angle = plane.pose_angle_deg
    if angle > options.max_pose_angle_deg:
        return PlacementCheck(
            False,
            f"the mirror pose angle is {angle:.1f} deg (limit {options.max_pose_angle_deg:.0f} deg): "
            "tilt the mirror towards the camera",
            angle,
            rims,
            lines,
            plane,
        )
    return PlacementCheck(True, "", angle, rims, lines, plane)


def solve_display_pose(
    camera: CameraModel,
    frames: Sequence[np.ndarray],
    radii: tuple[float, float],
    display_size: tuple[int, int],
    pitch_mm: float,
    options: SolveOptions = SolveOptions(),
    *,
    min_decoded_pixels: int = 200,
) -> DisplayMirrorResult:
    """Calibrate the display pose from a captured frame set.

    Parameters
    ----------
    camera : the calibrated camera model (intrinsics and distortion).
    frames : ``graycode.frame_count(W, H)`` images: black, white, then the column bits MSB
        first each followed by its inverse, then the row bits.
    radii : mirror ``(outer, inner)`` radius, mm.
    display_size : ``(W, H)`` display pixels; pitch_mm : display pixel pitch.
    min_decoded_pixels : fewer decoded camera pixels raise :class:`InsufficientCorrespondences`.

    The result's ``extra`` holds ``response_gamma`` (the camera response exponent estimated from
    the frames; 1.0 when it could not be, with a warning) and ``response_residual`` (the
    complement mismatch left, see :class:`~labtool.mirror.response.ResponseEstimate`; None when
    not measured).

    Raises the typed errors of :mod:`labtool.mirror.errors` (and :class:`InputError` for a frame
    set of the wrong length or size).
    """
    W, H = display_size
    need = graycode.frame_count(W, H)
    if len(frames) != need:
        raise InputError(
            f"a {W}x{H} display needs {need} frames (black, white, {need - 2} Gray-code), got {len(frames)}",
            advice="check --display and that the folder holds the whole scan",
        )
    black = _check_image(camera, frames[0])
    response = estimate_response_from_frames(frames)
    rims = detect_rims(black, camera, response_gamma=response.gamma)
    lines = detect_lines(black, rims, camera)
    plane = estimate_mirror_plane(
        camera, rims.outer.points, rims.inner.points, [ln.points for ln in lines], radii, options
    )
    mask = annulus_mask(rims, black.shape, margin_px=2.0)
    dec = graycode.decode(frames, W, H, mask=mask)
    # pixels where the display clearly shows: white - black at least 4x the decoding floor (20 grey
    # levels in 8 bits), far above the sensor noise
    unit = 257.0 if np.asarray(frames[0]).dtype == np.uint16 else 1.0
    lit = int(np.count_nonzero(mask & (dec.contrast >= 20.0 * unit)))
    if lit < max(0.02 * mask.sum(), 20):
        raise DisplayNotVisible(
            f"the display does not show in the mirror (white-black contrast on {lit} of "
            f"{int(mask.sum())} annulus pixels)",
            advice="turn the display on and tilt the mirror so that the camera sees the display in it",
        )
    if dec.n_valid < min_decoded_pixels:
        raise InsufficientCorrespondences(
            f"only {dec.n_valid} camera pixels decoded in the mirror (need {min_decoded_pixels})",
            advice="increase the display brightness or exposure, keep everything still during the scan",
        )
    if response.reason:  # said only now: a display that does not show has its own error
        warnings.warn(
            f"the camera response was not estimated ({response.reason}): the mirror rims are located "
            "in the grey levels as they are, which biases them unless the camera is linear",
            stacklevel=2,
        )
    corr = graycode.correspondences(dec)
    result = solve_from_features(
        camera, None, None, None, corr.display_px, corr.image_px, radii, pitch_mm, options, plane=plane
    )
    result.n_decoded_pixels = dec.n_valid
    result.extra.update(
        {
            "display_size": [W, H],
            "pitch_mm": pitch_mm,
            "radii_mm": list(radii),
            "lowest_bits": [dec.columns.lowest_bit, dec.rows.lowest_bit],
            "decode_threshold": dec.threshold,
            "n_groups": len(corr),
            "lines_px": [ln.line.tolist() for ln in lines],
            "line_lengths_px": [ln.length_px for ln in lines],
            "rim_points": [len(rims.outer.points), len(rims.inner.points)],
            "response_gamma": response.gamma,
            "response_residual": response.residual if np.isfinite(response.residual) else None,
        }
    )
    return result
