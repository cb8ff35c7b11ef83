"""Rig axes: their configuration, the controller status, and the soft-limit checks every
:class:`~devices.base.Rig` runs before it sends a move. Units: degrees for rotary axes, mm for
linear ones, feeds in units/min."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from labtool.errors import LimitViolation


@dataclass(frozen=True)
class AxisConfig:
    """One rig axis.

    name: the controller's axis letter (``"X"``, ``"Y"``, ``"Z"``).
    kind: ``"rotary"`` (degrees) or ``"linear"`` (mm).
    min, max: soft limits in the axis unit; no move outside is ever sent.
    max_feed: the highest feed, units/min.
    home: the axis position after homing.
    role: how the simulated lab moves the target (``pan``, ``tilt``, ``roll``, ``x``, ``y``, ``z``).
    resolution: commanded positions are rounded to this (the G-code has 3 decimals).
    """

    name: str
    kind: Literal["rotary", "linear"]
    min: float
    max: float
    max_feed: float
    home: float = 0.0
    role: str | None = None
    resolution: float = 0.001

    @property
    def unit(self) -> str:
        return "deg" if self.kind == "rotary" else "mm"


@dataclass(frozen=True)
class RigStatus:
    """A controller status: ``state`` (GRBL's: Idle, Run, Hold:0, Alarm, Home, ...) and the
    machine ``position`` per configured axis in axis units."""

    state: str
    position: dict[str, float]


def axis_named(rig: str, axes: Sequence[AxisConfig], name: str) -> AxisConfig:
    """The axis called ``name``; :class:`LimitViolation` naming the rig for an unknown axis."""
    for a in axes:
        if a.name == name:
            return a
    raise LimitViolation(f"rig {rig} has no axis {name!r} (axes: {[a.name for a in axes]})")


def check_target(rig: str, axes: Sequence[AxisConfig], target: Mapping[str, float]) -> dict[str, float]:
    """``target`` (axis letter -> position, axis units) rounded to each axis' resolution;
    :class:`LimitViolation` if it is empty, names an unknown axis, or lies outside a soft limit."""
    if not target:
        raise LimitViolation(f"rig {rig}: empty move")
    out = {}
    for name, value in target.items():
        ax = axis_named(rig, axes, name)
        v = float(value)
        if not np.isfinite(v) or not ax.min <= v <= ax.max:
            raise LimitViolation(
                f"rig {rig}: {name} = {v:g} {ax.unit} is outside the soft limits "
                f"[{ax.min:g}, {ax.max:g}] {ax.unit}; nothing was sent"
            )
        out[name] = round(round(v / ax.resolution) * ax.resolution, 9)
    return out


def check_feed(
    rig: str, axes: Sequence[AxisConfig], target: Mapping[str, float], feed: float | None
) -> float | None:
    """The feed (units/min) of a move of the ``target`` axes: None stays None (the rapid rate);
    :class:`LimitViolation` unless ``0 < feed <= `` the smallest ``max_feed`` of those axes."""
    if feed is None:
        return None
    top = min(axis_named(rig, axes, n).max_feed for n in target)
    if not 0 < feed <= top:
        raise LimitViolation(f"rig {rig}: feed {feed:g}/min is outside (0, {top:g}]; nothing was sent")
    return float(feed)
