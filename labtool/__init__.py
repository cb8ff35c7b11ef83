"""labtool: acquisition and calibration for active vision rigs.

The package is layered; imports point one way only::

    geometry <- models <- detect / sim <- calib <- recipe <- cli / tui

See ``docs/conventions.md`` for units, frames and pixel conventions.
"""

__version__ = "0.1.0"
