"""labtool's devices: cameras, projectors and serial rigs, each with a simulated backend.

Interfaces are in :mod:`devices.base` (:class:`Camera`, :class:`Projector`, :class:`Rig`);
backends in ``camera_*``, ``projector_*``, :mod:`devices.grbl` and :mod:`devices.rig_sim`;
profiles (TOML) in :mod:`devices.profiles`; the simulated lab the sim backends share in
:mod:`devices.sim_lab`; capture modes in :mod:`devices.sweep`. Backends are imported lazily by
:func:`build_devices`, so optional dependencies (pygame) load only when chosen.

    >>> from devices import build_devices, rig_sweep, sweep_positions   # doctest: +SKIP
    >>> with build_devices("sim") as d:                                  # doctest: +SKIP
    ...     views = rig_sweep(d.rig, d.camera, sweep_positions(d.rig, 12))
"""

from .axes import AxisConfig, RigStatus
from .base import Camera, CameraFrame, Device, Projector, Rig
from .factory import DeviceSet, build_devices, build_lab
from .profiles import DEFAULT_PROFILE, Profile, list_profiles, load_profile
from .sim_lab import SimLab
from .sweep import SweepFrame, capture_pattern, gimbal_positions, grab_fresh, rig_sweep, sweep_positions

__all__ = [
    "DEFAULT_PROFILE",
    "AxisConfig",
    "Camera",
    "CameraFrame",
    "Device",
    "DeviceSet",
    "Profile",
    "Projector",
    "Rig",
    "RigStatus",
    "SimLab",
    "SweepFrame",
    "build_devices",
    "build_lab",
    "capture_pattern",
    "gimbal_positions",
    "grab_fresh",
    "list_profiles",
    "load_profile",
    "rig_sweep",
    "sweep_positions",
]
