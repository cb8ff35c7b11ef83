"""The GRBL rig over a real pty against the emulator: faults and the state each one leaves.

Every test ends by checking the emulator's log: no motion target outside the soft limits was
ever sent.
"""

from __future__ import annotations

import os
import time
import tty

import pytest
from devices_helpers import FAST, GIMBAL, out_of_range

from devices.grbl.connection import GrblConnection
from devices.grbl.rig import GrblRig
from labtool.errors import DeviceError, DeviceProtocolError, DeviceTimeout, NotConnected, RigAlarm


@pytest.fixture
def rig(grbl, emulator):
    grbl.open()
    grbl.home()
    yield grbl
    assert out_of_range(emulator.targets) == []


def notes(rig: GrblRig) -> list[str]:
    return [text for _, kind, text in rig.connection.log if kind == "note"]


def test_homing_moves_and_status(rig, emulator):
    assert rig.connection.version == "1.1h"
    assert emulator.lines() == ["<soft-reset>", "$H", "G21 G90"]
    assert rig.move_to({"X": -12.5, "Y": 33.125}) == {"X": -12.5, "Y": 33.125}
    st = rig.status()
    assert st.state == "Idle" and st.position == {"X": -12.5, "Y": 33.125}
    assert emulator.lines()[-1] == "G0 X-12.5 Y33.125"
    assert emulator.machine.pos["X"] == -12.5  # what the controller holds, not just what it said


def test_a_dropped_reply_times_out_and_is_retried(rig, emulator):
    emulator.inject("drop:G0")
    t0 = time.monotonic()
    assert rig.move_to({"X": 10.0}) == {"X": 10.0, "Y": 0.0}
    waited = time.monotonic() - t0
    assert waited >= FAST["timeout_s"]  # it waited for the reply (a lower bound: load only makes it longer)
    assert emulator.lines()[-2:] == ["G0 X10", "G0 X10"]  # the same absolute move, re-sent
    assert any("'G0 X10': timeout (attempt 1 of 3)" in n for n in notes(rig))


def test_replies_lost_on_every_attempt_give_a_timeout(rig, emulator):
    emulator.inject("drop:G0*3")
    with pytest.raises(DeviceTimeout, match=r"no reply to 'G0 X10' after 3 attempt\(s\)"):
        rig.move_to({"X": 10.0})
    assert rig.is_open and rig.homed  # documented state: open, usable
    assert rig.move_to({"X": 0.0}) == {"X": 0.0, "Y": 0.0}


def test_a_lost_homing_reply_is_recovered_from_the_status(grbl, emulator):
    grbl.homing_timeout_s = 0.4
    emulator.inject("drop:$H")
    with grbl:
        assert grbl.home() == {"X": 0.0, "Y": 0.0}
        assert grbl.homed
    assert "$H: reply lost, but the controller is idle at home" in notes(grbl)


def test_a_garbled_reply_is_retried(rig, emulator):
    emulator.inject("garble:G0")
    assert rig.move_to({"Y": -20.0})["Y"] == -20.0
    assert any("garbled reply" in n for n in notes(rig))


def test_replies_garbled_on_every_attempt_are_a_protocol_error(rig, emulator):
    emulator.inject("garble:G0*3")
    with pytest.raises(DeviceProtocolError, match=r"garbled reply to 'G0 Y-20': '\w+'"):
        rig.move_to({"Y": -20.0})
    assert rig.is_open
    assert rig.move_to({"Y": 0.0})["Y"] == 0.0


@pytest.mark.parametrize("kind", ["drop", "garble"])
def test_lost_or_garbled_status_reports_are_queried_again(rig, emulator, kind):
    emulator.inject(f"{kind}:?")
    assert rig.status().state == "Idle"
    assert any("status query" in n for n in notes(rig))


def test_an_alarm_mid_move_refuses_moves_until_homed(rig, emulator):
    emulator.machine.speedup = 2.0  # 50 degrees take 0.4 s: the switch trips after 0.2 s
    emulator.inject("alarm")
    with pytest.raises(RigAlarm, match=r"ALARM:1 \(Hard limit triggered"):
        rig.move_to({"X": 50.0})
    assert rig.is_open and not rig.homed and rig.alarm == 1
    assert 0.0 < emulator.machine.pos["X"] < 50.0  # halted where it was
    with pytest.raises(DeviceError, match="not homed"):
        rig.move_to({"X": 0.0})
    n = len(emulator.lines())
    rig.home()  # a hard limit needs a reset first, then $H
    assert emulator.lines()[n:] == ["<soft-reset>", "$H", "G21 G90"]
    assert rig.move_to({"X": 5.0})["X"] == 5.0 and rig.alarm is None


def test_a_disconnect_mid_move_closes_the_rig(rig, emulator):
    emulator.machine.speedup = 2.0
    emulator.inject("disconnect")
    with pytest.raises(DeviceError, match="lost the serial connection") as info:
        rig.move_to({"X": -40.0, "Y": 40.0})
    assert "check the cable" in str(info.value)
    assert not rig.is_open and not rig.homed
    with pytest.raises(NotConnected):
        rig.status()
    rig.close()
    assert emulator.lines()[-1] == "<disconnect>" and not emulator.connected


def test_a_move_over_its_time_budget_is_stopped(grbl, emulator):
    grbl.move_timeout_margin_s = 0.1
    with grbl:
        grbl.home()
        emulator.machine.speedup = 0.2  # the motor runs 5x slower than configured: 60 deg takes 5 s
        with pytest.raises(DeviceTimeout, match=r"did not finish within .* the rig was stopped"):
            grbl.move_to({"X": 60.0})
        assert emulator.lines()[-2:] == ["!", "<soft-reset>"]
        assert grbl.status().state == "Idle"


def test_the_emulator_refuses_travel_beyond_its_limits(emulator):
    """The controller's own soft limits (second line of defence), on a raw connection."""
    conn = GrblConnection(emulator.port, timeout_s=0.3)
    conn.open()
    try:
        conn.command("$X")
        with pytest.raises(RigAlarm, match="ALARM:2"):
            conn.command("G0 X500")
        with pytest.raises(DeviceTimeout):  # locked: nothing is answered until a reset
            conn.command("G0 X1", retry_safe=False)
    finally:
        conn.close()


def test_error_replies_name_the_command_and_meaning(emulator):
    conn = GrblConnection(emulator.port, timeout_s=0.3)
    conn.open()
    try:
        with pytest.raises(RigAlarm, match="locked in the alarm state"):
            conn.command("G0 X1")  # error:9 before homing
        conn.command("$X")
        with pytest.raises(DeviceProtocolError, match=r"'G5' rejected with error:20 \(Unsupported"):
            conn.command("G5")
    finally:
        conn.close()


def test_serial_trace_through_spy(tmp_path, emulator):
    trace = tmp_path / "trace.txt"
    rig = GrblRig(emulator.port, GIMBAL, trace=str(trace), **FAST)
    with rig:
        rig.home()
    text = trace.read_text()
    assert "TX" in text and "RX" in text and "24 48" in text  # "$H" in hex


def test_no_banner_is_a_timeout(tmp_path):
    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        rig = GrblRig(os.ttyname(slave), GIMBAL, startup_timeout_s=0.2)
        with pytest.raises(DeviceTimeout, match="no GRBL banner"):
            rig.open()
        assert not rig.is_open and not rig.connection.is_open
    finally:
        os.close(master)
        os.close(slave)


def test_a_missing_port_is_a_device_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open the serial port"):
        GrblRig(str(tmp_path / "ttyUSB9"), GIMBAL).open()
