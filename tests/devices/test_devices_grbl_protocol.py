"""The GRBL protocol layer from strings alone, and the emulated machine with explicit time."""

from __future__ import annotations

import pytest

from devices.grbl import codes
from devices.grbl import protocol as p
from devices.grbl.emulator import Fault
from devices.grbl.machine import GrblMachine, MachineAxis
from labtool.errors import InputError

# -- parsing ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("ok", p.Ok()),
        ("ok\r", p.Ok()),
        ("error:9", p.Error(9, "G-code locked out during alarm or jog state.")),
        ("error:99", p.Error(99, "unknown GRBL error code 99")),
        ("ALARM:2", p.Alarm(2, codes.ALARMS[2])),
        ("Grbl 1.1h ['$' for help]", p.Welcome("1.1h")),
        ("Grbl 0.9j", p.Welcome("0.9j")),
        ("[MSG:'$H'|'$X' to unlock]", p.Feedback("MSG", "'$H'|'$X' to unlock")),
        (
            "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]",
            p.Feedback("GC", "G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0"),
        ),
        ("$110=3600.000", p.Setting(110, "3600.000")),
    ],
)
def test_replies(line, expected):
    assert p.parse_line(line) == expected


def test_status_reports_of_grbl_1_1():
    st = p.parse_line("<Run|MPos:12.500,-3.000,0.000|FS:1800,0|WCO:0.000,0.000,0.000>")
    assert (st.state, st.substate, st.feed) == ("Run", None, 1800.0)
    assert st.position == {"X": 12.5, "Y": -3.0, "Z": 0.0} and st.wpos is None
    hold = p.parse_line("<Hold:0|MPos:1,2,3|FS:0,0>")
    assert hold.full_state == "Hold:0" and hold.substate == 0
    door = p.parse_line("<Door:1|WPos:-1.5,2.25,0.000|F:500|Pn:XZ>")
    assert door.state == "Door" and door.mpos is None and door.position == {"X": -1.5, "Y": 2.25, "Z": 0.0}
    assert door.feed == 500.0


def test_status_reports_of_grbl_0_9():
    st = p.parse_line("<Idle,MPos:5.529,30.860,-7.000,WPos:1.529,-5.440,-0.000>")
    assert st.state == "Idle" and st.mpos == {"X": 5.529, "Y": 30.86, "Z": -7.0}
    assert st.wpos == {"X": 1.529, "Y": -5.44, "Z": -0.0} and st.position == st.mpos


@pytest.mark.parametrize(
    "line",
    [
        "o#k",
        "OK",
        "error:",
        "erO:9",
        "ALARM:x",
        "<Idle|MPos:1.0,x,0|FS:0,0>",
        "<Bogus|MPos:1,2,3>",
        "<Idle|FS:0,0>",
        "<Idle|MPos:1,2,3,4,5,6,7>",
        "<Hold:z|MPos:1,2,3>",
        "<Idle|MPos:1.000,2.000",
        "\x00\xff",
        "",
    ],
)
def test_anything_else_is_garbled_never_an_exception(line):
    assert p.parse_line(line) == p.Garbled(line)


# -- encoding -----------------------------------------------------------------------------------


def test_moves_and_numbers():
    assert p.encode_move({"X": 12.5, "Y": -3}) == b"G0 X12.5 Y-3\n"
    assert p.encode_move({"Z": 0.0001}, feed=1800.0) == b"G1 Z0.0001 F1800\n"
    assert p.format_number(12.345000000000001) == "12.345"
    assert p.format_number(-0.00001) == "0"
    assert float(p.format_number(-44.342)) == -44.342
    with pytest.raises(ValueError):
        p.encode_move({})
    with pytest.raises(ValueError):
        p.encode_move({"Q": 1.0})


@pytest.mark.parametrize("bad", ["G0 X1\nG0 X2", "G0 X1?", "!", "\x18", "G1 X" + "1" * 80])
def test_lines_never_carry_realtime_bytes_or_breaks(bad):
    with pytest.raises(ValueError):
        p.encode_line(bad)


def test_decode_words():
    assert p.decode_words("g1 x12.5 (a comment) Y-3 F600 ; tail") == [
        ("G", 1.0),
        ("X", 12.5),
        ("Y", -3.0),
        ("F", 600.0),
    ]
    with pytest.raises(ValueError) as info:
        p.decode_words("G1 X")
    assert info.value.args[1] == 2
    with pytest.raises(ValueError) as info:
        p.decode_words("12")
    assert info.value.args[1] == 1


def test_code_tables():
    assert len(codes.ERRORS) == 36 and len(codes.ALARMS) == 10
    assert "Hard limit" in codes.alarm_meaning(1) and "Reset while in motion" in codes.alarm_meaning(3)
    assert set(codes.CRITICAL_ALARMS) == {1, 2}
    assert 2 not in codes.POSITION_LOST_ALARMS


@pytest.mark.parametrize(
    ("text", "fault"),
    [
        ("drop", Fault("drop", "", 1, 1)),
        ("garble:G0@2", Fault("garble", "G0", 2, 1)),
        ("drop:?*3", Fault("drop", "?", 1, 3)),
        ("disconnect@4", Fault("disconnect", "", 4, 1)),
    ],
)
def test_fault_specs(text, fault):
    assert Fault.parse(text) == fault


@pytest.mark.parametrize("bad", ["explode", "drop@0", "drop@x", "garble*0"])
def test_bad_fault_specs(bad):
    with pytest.raises(InputError, match="bad fault"):
        Fault.parse(bad)


# -- the emulated machine, with time passed in ---------------------------------------------------


def machine(**kw) -> GrblMachine:
    return GrblMachine([MachineAxis("X", -90, 90, 600.0), MachineAxis("Y", -10, 10, 60.0, home=5.0)], **kw)


def test_starts_locked_and_homes_with_a_deferred_ok():
    m = machine()
    assert m.banner()[-1] == "[MSG:'$H'|'$X' to unlock]"
    assert m.line("G0 X1", 0.0) == ["error:9"]
    assert m.line("$H", 0.0) == []
    assert m.status(0.1).startswith("<Home|")
    assert m.line("G0 X1", 0.2) == []  # queued: GRBL does not read while homing
    assert m.tick(0.4) == []
    t_done = 0.5 + 60 * 5 / 30  # 5 units of Y at half of 60/min, plus 0.5 s
    assert m.tick(t_done + 0.01) == ["ok", "ok"]
    assert m.homed and m.pos["Y"] == 5.0 and m.state == "Run"


def test_moves_are_timed_interpolated_and_queued():
    m = machine(homing_required=False)
    assert m.line("G0 X60", 0.0) == ["ok"]  # 60 at 600/min: 6 s
    assert m.position(3.0)["X"] == pytest.approx(30.0)
    assert m.status(3.0) == "<Run|MPos:30.000,0.000,0.000|FS:0,0>"
    assert m.line("G91 G1 X-10 F60", 3.0) == ["ok"]  # relative, queued after the first: +10 s
    assert m.time_to_idle(3.0) == pytest.approx(13.0)
    assert m.position(11.0)["X"] == pytest.approx(55.0)
    m.tick(16.01)
    assert m.state == "Idle" and m.pos["X"] == 50.0 and not m.absolute
    assert m.line("G90 G20 G0 X1", 20.0) == ["ok"]  # inches
    m.tick(100.0)
    assert m.pos["X"] == pytest.approx(25.4)


def test_feed_hold_resume_and_reset():
    m = machine(homing_required=False, hold_decel_s=0.1)
    m.line("G0 X60", 0.0)
    m.realtime(ord("!"), 2.0)
    assert m.status(2.05).startswith("<Hold:1|MPos:20.000")
    assert m.status(5.0).startswith("<Hold:0|MPos:20.000")
    m.realtime(ord("~"), 5.0)
    assert m.position(7.0)["X"] == pytest.approx(40.0)
    out = m.realtime(0x18, 7.0)  # reset while moving: position lost
    assert out[0] == "ALARM:3" and out[-1] == "[MSG:'$H'|'$X' to unlock]" and not m.homed
    assert m.line("$X", 7.1) == ["[MSG:Caution: Unlocked]", "ok"] and m.state == "Idle"
    m.line("G0 X0", 8.0)
    m.realtime(ord("!"), 9.0)
    assert m.realtime(0x18, 9.5)[:2] == ["", "Grbl 1.1h ['$' for help]"]  # hold complete: no alarm
    assert m.state == "Idle" and m.pos["X"] == pytest.approx(30.0)


def test_soft_limit_alarm_blocks_until_reset():
    m = machine(homing_required=False)
    assert m.line("G0 X95", 0.0) == ["ALARM:2", "[MSG:Reset to continue]"]
    assert m.targets == [{"X": 95.0, "Y": 0.0, "Z": 0.0}] and m.pos["X"] == 0.0
    assert m.line("$X", 0.1) == []  # not even read until a reset
    assert m.realtime(0x18, 0.2)[-1] == "[MSG:'$H'|'$X' to unlock]"
    assert m.line("$X", 0.3)[-1] == "ok"


@pytest.mark.parametrize(
    ("line", "reply"),
    [
        ("G1 X1", "error:22"),  # no feed yet
        ("G5", "error:20"),
        ("X1", "error:31"),
        ("G0 G1 X1", "error:21"),
        ("G0 X1 X2", "error:25"),
        ("G0 X", "error:2"),
        ("$Q", "error:3"),
        ("", "ok"),
        ("G21 G90", "ok"),
    ],
)
def test_line_errors(line, reply):
    assert machine(homing_required=False).line(line, 0.0)[-1] == reply


def test_system_commands():
    m = machine(homing_required=False)
    assert "$110=600.000" in m.line("$$", 0.0)
    assert m.line("$I", 0.0)[0].startswith("[VER:1.1h")
    assert m.line("$G", 0.0)[0] == "[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]"
    m.line("G0 X10", 0.0)
    assert m.line("$H", 0.1) == ["error:8"]  # not while moving


def test_deferred_replies_are_never_lost_by_a_query():
    """Homing ends between two serve-loop ticks and a status query advances the clock first."""
    m = machine()
    m.line("$H", 0.0)
    assert m.realtime(ord("?"), 60.0) == ["ok", "<Idle|MPos:0.000,5.000,0.000|FS:0,0>"]
    m2 = machine()
    m2.line("$H", 0.0)
    assert m2.position(60.0)["Y"] == 5.0 and m2.time_to_idle(60.0) == 0.0
    assert m2.tick(60.0) == ["ok"] and m2.tick(61.0) == []
