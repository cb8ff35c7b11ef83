"""Fixtures for the device tests: a small simulated lab, pty emulators, an isolated config folder."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from devices_helpers import FAST, GIMBAL, small_lab

from devices.grbl.emulator import GrblEmulator
from devices.grbl.machine import MachineAxis
from devices.grbl.rig import GrblRig
from devices.sim_lab import SimLab


@pytest.fixture(autouse=True)
def _isolated_config(tmp_path_factory, monkeypatch):
    """Profiles in the user's real config folder must not leak into the tests."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("xdg")))


@pytest.fixture
def lab() -> SimLab:
    return small_lab()


@pytest.fixture
def emulator() -> Iterator[GrblEmulator]:
    """A GRBL emulator for the gimbal (travel 5 degrees beyond the soft limits), 50x real time."""
    emu = GrblEmulator(
        [MachineAxis(a.name, a.min - 5, a.max + 5, a.max_feed, a.home) for a in GIMBAL], speedup=50
    )
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def grbl(emulator) -> Iterator[GrblRig]:
    """A :class:`GrblRig` connected to :func:`emulator` over its pty (not yet opened)."""
    rig = GrblRig(emulator.port, GIMBAL, startup_timeout_s=1.0, **FAST)
    yield rig
    rig.close()
