"""The one error tree of labtool.

Every failure an operator can cause or meet is a subclass of :class:`LabtoolError`. Frontends
(CLI, TUI) catch ``LabtoolError`` and show ``str(err)`` as one line; anything else escaping to the
user is a bug. Each error may carry ``advice``: what the operator should do next.

Exit codes used by the CLI: :class:`InputError` -> 2, :class:`CalibrationError` -> 3,
:class:`DeviceError` -> 4.
"""

from __future__ import annotations


class LabtoolError(Exception):
    """Root of all labtool errors.

    Parameters
    ----------
    message:
        What went wrong, naming the file, device or parameter concerned.
    advice:
        Optional: what to do about it. Appended to ``str(err)`` after " - ".
    """

    exit_code = 1

    def __init__(self, message: str, *, advice: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.advice = advice

    def __str__(self) -> str:
        return f"{self.message} - {self.advice}" if self.advice else self.message


# ---------------------------------------------------------------------------------------------
# Input: the operator gave something unusable.


class InputError(LabtoolError):
    """Bad input from the operator: a file, an argument, a recipe. CLI exit code 2."""

    exit_code = 2


class ImageReadError(InputError):
    """An image file could not be read or decoded."""


class ShapeError(InputError, ValueError):
    """An array argument has the wrong shape. The message gives the expected and actual shape."""


class RecipeError(InputError):
    """A recipe file is malformed: TOML syntax, unknown step kind, wrong type or missing key."""


class SessionError(InputError):
    """A session folder is missing, incomplete or inconsistent."""


class RecordingError(SessionError):
    """The session's Rerun recording could not be written: the store holds data the recorder cannot
    read (the message names the file), or the file system refused the ``.rrd``. The session's
    results are untouched; a run whose recording failed ends ``failed``, not ``done``."""


# ---------------------------------------------------------------------------------------------
# Calibration: the input was readable but does not determine the answer.


class CalibrationError(LabtoolError):
    """A calibration could not be computed from the given data. CLI exit code 3."""

    exit_code = 3


class DegenerateInputError(CalibrationError):
    """The data are degenerate: too few usable views, parallel planes, fronto-parallel views,
    or a non-positive-definite image of the absolute conic."""


class ToneCurveError(CalibrationError):
    """The camera's tone curve is not one the detector can undo (an S-curve, contrast or
    sharpening): edges cannot be located in linear light, and the calibration would be biased
    beyond its own error bars."""


class ConvergenceError(CalibrationError):
    """An iterative refinement did not converge to a usable solution."""


# ---------------------------------------------------------------------------------------------
# Devices.


class DeviceError(LabtoolError):
    """A device failed: camera, projector, display or rig. CLI exit code 4."""

    exit_code = 4


class NotConnected(DeviceError):
    """An operation needs an open device, but it is closed or was never opened."""


class DeviceTimeout(DeviceError):
    """A device did not answer in time (grab, serial reply, motion completion)."""


class LimitViolation(DeviceError):
    """A commanded rig move lies outside the configured soft limits; nothing was sent."""


class RigAlarm(DeviceError):
    """The rig controller reported an alarm (e.g. GRBL ``ALARM:N``) and needs attention."""


class DeviceProtocolError(DeviceError):
    """A device sent a reply that does not parse or reported an error code."""


class Cancelled(LabtoolError):
    """The operator or a frontend cancelled the running work."""
