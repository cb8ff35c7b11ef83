"""Shared constants and helpers of the device tests (imported by name: keep this module name unique)."""

from __future__ import annotations

from devices.axes import AxisConfig
from devices.factory import build_lab
from devices.profiles import load_profile
from devices.sim_lab import SimLab
from labtool.sim import RenderSettings

# The sim profile's gimbal: X pans, Y tilts (degrees, degrees/min).
GIMBAL = (
    AxisConfig("X", "rotary", -60.0, 60.0, 3600.0, 0.0, "pan"),
    AxisConfig("Y", "rotary", -55.0, 55.0, 3600.0, 0.0, "tilt"),
)
# Short timeouts: a lost reply costs 0.15 s.
FAST = dict(timeout_s=0.15, retries=2, poll_interval_s=0.005, hold_settle_s=0.05, homing_timeout_s=2.0)


def small_lab(scale: float = 0.25) -> SimLab:
    """The sim profile's lab seen by a 320x240 camera, rendered with 2x2 supersampling."""
    lab = build_lab(load_profile("sim"), scale=scale)
    lab.settings = RenderSettings(supersample=2, blur_px=0.7, noise_grey=1.0)
    return lab


def out_of_range(targets: list[dict[str, float]], axes=GIMBAL) -> list[dict[str, float]]:
    """The motion targets (as logged by the emulator) that leave the soft limits of ``axes``."""
    lim = {a.name: (a.min, a.max) for a in axes}
    return [t for t in targets if any(not lim[n][0] <= v <= lim[n][1] for n, v in t.items() if n in lim)]
