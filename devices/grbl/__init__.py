"""GRBL over serial: :mod:`.protocol` (pure encode/parse), :mod:`.connection` (pyserial, lock,
timeouts, retries), :mod:`.rig` (the :class:`~devices.base.Rig`), :mod:`.machine` and
:mod:`.emulator` (a GRBL state machine served on a pty, with fault injection)."""

from .connection import GrblConnection
from .emulator import Fault, GrblEmulator
from .machine import GrblMachine, MachineAxis
from .rig import GrblRig

__all__ = ["Fault", "GrblConnection", "GrblEmulator", "GrblMachine", "GrblRig", "MachineAxis"]
