"""The rig contract on the sim rig and on a GRBL rig talking to an emulator it did not start."""

from __future__ import annotations

import pytest
from contracts import RigCase, RigContract
from devices_helpers import FAST, GIMBAL

from devices.axes import AxisConfig
from devices.rig_sim import SimRig
from labtool.errors import DeviceError


class TestSimRig(RigContract):
    @pytest.fixture
    def case(self, lab):
        rig = SimRig(GIMBAL, lab=lab, speedup=50, **FAST)

        def sent():
            return rig.emulator.targets if rig.emulator else []

        def slow():
            rig.emulator.machine.speedup = 0.5  # 60 degrees take 2 s

        yield RigCase(rig, sent, slow)
        rig.close()

    def test_moves_the_simulated_lab(self, lab):
        with SimRig(GIMBAL, lab=lab, speedup=50, **FAST) as rig:
            rig.home()
            rig.move_to({"X": 12.5, "Y": -7.25})
        assert lab.snapshot().axes == {"X": 12.5, "Y": -7.25}


class TestGrblRigOnEmulator(RigContract):
    @pytest.fixture
    def case(self, grbl, emulator):
        def slow():
            emulator.machine.speedup = 0.5

        return RigCase(grbl, lambda: emulator.targets, slow)


@pytest.mark.parametrize("n_axes", [1, 2, 3])
def test_one_to_three_axes_rotary_or_linear(n_axes):
    axes = (
        AxisConfig("X", "rotary", -180, 180, 7200, 0.0, "pan"),
        AxisConfig("Y", "linear", 0, 200, 6000, 0.0, "y"),
        AxisConfig("Z", "linear", -50, 50, 6000, 10.0, "z"),
    )[:n_axes]
    with SimRig(axes, speedup=100, **FAST) as rig:
        rig.home()
        target = {a.name: a.max - 1 for a in axes}
        assert rig.move_to(target, feed=3000) == pytest.approx(target, abs=1e-3)
        assert rig.emulator.lines()[-1].startswith("G1 ") and rig.emulator.lines()[-1].endswith("F3000")
    assert [a.unit for a in axes] == ["deg", "mm", "mm"][:n_axes]


def test_bad_axis_sets_are_refused():
    with pytest.raises(DeviceError, match="1 to 3 distinct axes"):
        SimRig((), speedup=1)
    with pytest.raises(DeviceError, match="1 to 3 distinct axes"):
        SimRig((GIMBAL[0], GIMBAL[0]), speedup=1)
