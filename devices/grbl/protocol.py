"""The GRBL serial protocol as pure functions: encode commands, parse reply and status lines.

No I/O happens here. Line commands end in ``\\n`` and are answered by ``ok`` or ``error:N``;
the real-time commands ``?`` (status report), ``!`` (feed hold), ``~`` (cycle start) and
``\\x18`` (soft reset) are single bytes that GRBL acts on wherever they appear in the stream and
that get no ``ok``. Unsolicited lines are ``ALARM:N``, the welcome banner
``Grbl 1.1h ['$' for help]`` and feedback in brackets (``[MSG:...]``, ``[GC:...]``).

GRBL calls every axis unit "mm"; a rotary axis configured in steps per degree speaks degrees,
and its feed is then in degrees/min.

    >>> parse_line("<Idle|MPos:1.000,-2.500,0.000|FS:0,0>")
    Status(state='Idle', substate=None, mpos={'X': 1.0, 'Y': -2.5, 'Z': 0.0}, wpos=None, feed=0.0)
    >>> encode_move({"X": 12.5, "Y": -3}, feed=600)
    b'G1 X12.5 Y-3 F600\\n'
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

from .codes import alarm_meaning, error_meaning

STATUS_QUERY = b"?"
FEED_HOLD = b"!"
CYCLE_START = b"~"
SOFT_RESET = b"\x18"
REALTIME_BYTES = frozenset(b"?!~\x18")
AXIS_LETTERS = "XYZABC"
STATES = ("Idle", "Run", "Hold", "Jog", "Alarm", "Door", "Check", "Home", "Sleep")
MAX_LINE = 80  # GRBL's line buffer; longer lines get error:11

HOME = "$H"
UNLOCK = "$X"
ABSOLUTE_MM = "G21 G90"  # units mm (G21, modal group 6) and absolute distances (G90, group 3)
RELATIVE = "G91"
ABSOLUTE = "G90"


@dataclass(frozen=True)
class Ok:
    """``ok``: the previous line command was accepted."""


@dataclass(frozen=True)
class Error:
    """``error:N``: the previous line command was rejected; ``meaning`` from GRBL's table."""

    code: int
    meaning: str


@dataclass(frozen=True)
class Alarm:
    """``ALARM:N``: the controller entered the alarm state (unsolicited)."""

    code: int
    meaning: str


@dataclass(frozen=True)
class Status:
    """A status report ``<State|MPos:...|FS:...>``.

    state: one of :data:`STATES`; substate: the number after ``Hold:``/``Door:`` or ``None``.
    mpos / wpos: machine / work position per axis letter (axis units), whichever was reported.
    feed: current feed (units/min) or ``None`` when not reported.
    """

    state: str
    substate: int | None
    mpos: dict[str, float] | None
    wpos: dict[str, float] | None
    feed: float | None

    @property
    def position(self) -> dict[str, float]:
        """The machine position if reported, else the work position."""
        return dict(self.mpos if self.mpos is not None else self.wpos or {})

    @property
    def full_state(self) -> str:
        return self.state if self.substate is None else f"{self.state}:{self.substate}"


@dataclass(frozen=True)
class Welcome:
    """The banner GRBL prints after a reset, e.g. ``Grbl 1.1h ['$' for help]``."""

    version: str


@dataclass(frozen=True)
class Feedback:
    """A bracketed message such as ``[MSG:'$H'|'$X' to unlock]``; ``kind`` is ``MSG``, ``GC``, ..."""

    kind: str
    text: str


@dataclass(frozen=True)
class Setting:
    """A ``$N=value`` line of the settings dump (``$$``)."""

    key: int
    value: str


@dataclass(frozen=True)
class Garbled:
    """A line that is none of the above (noise on the wire, a foreign device)."""

    raw: str


Reply = Ok | Error | Alarm | Status | Welcome | Feedback | Setting | Garbled

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)"
_ERROR_RE = re.compile(r"error:(\d+)")
_ALARM_RE = re.compile(r"ALARM:(\d+)")
_WELCOME_RE = re.compile(r"Grbl (\S+)(?: \[.*\])?")
_FEEDBACK_RE = re.compile(r"\[([A-Z]+):?(.*)\]")
_SETTING_RE = re.compile(r"\$(\d+)=(\S+)")
_VEC_RE = re.compile(rf"{_NUM}(?:,{_NUM})*")


def parse_line(line: str) -> Reply:
    """Classify one received line (without its line ending). Never raises: anything that does not
    parse comes back as :class:`Garbled`."""
    s = line.strip()
    if s == "ok":
        return Ok()
    if m := _ERROR_RE.fullmatch(s):
        code = int(m.group(1))
        return Error(code, error_meaning(code))
    if m := _ALARM_RE.fullmatch(s):
        code = int(m.group(1))
        return Alarm(code, alarm_meaning(code))
    if s.startswith("<") and s.endswith(">"):
        return _parse_status(s) or Garbled(line)
    if m := _WELCOME_RE.fullmatch(s):
        return Welcome(m.group(1))
    if m := _FEEDBACK_RE.fullmatch(s):
        return Feedback(m.group(1), m.group(2))
    if m := _SETTING_RE.fullmatch(s):
        return Setting(int(m.group(1)), m.group(2))
    return Garbled(line)


def _parse_vector(text: str) -> dict[str, float] | None:
    if not _VEC_RE.fullmatch(text):
        return None
    vals = [float(v) for v in text.split(",")]
    if len(vals) > len(AXIS_LETTERS):
        return None
    return dict(zip(AXIS_LETTERS, vals, strict=False))


def _parse_state(text: str) -> tuple[str, int | None] | None:
    name, _, sub = text.partition(":")
    if name not in STATES:
        return None
    if not sub:
        return name, None
    return (name, int(sub)) if sub.isdigit() else None


def _parse_status(s: str) -> Status | None:
    body = s[1:-1]
    # GRBL 1.1 separates fields by '|'; 0.9 by ',' before a letter: <Idle,MPos:0.000,0.000,0.000,WPos:...>
    fields = body.split("|") if "|" in body else re.split(r",(?=[A-Za-z])", body)
    state = _parse_state(fields[0])
    if state is None:
        return None
    mpos = wpos = None
    feed = None
    for f in fields[1:]:
        key, sep, val = f.partition(":")
        if not sep:
            return None
        if key in ("MPos", "WPos"):
            vec = _parse_vector(val)
            if vec is None:
                return None
            mpos, wpos = (vec, wpos) if key == "MPos" else (mpos, vec)
        elif key in ("FS", "F"):
            vec = _parse_vector(val)
            if vec is None:
                return None
            feed = next(iter(vec.values()))
    if mpos is None and wpos is None:
        return None
    return Status(state[0], state[1], mpos, wpos, feed)


def format_number(value: float) -> str:
    """A G-code number: up to 4 decimals, no trailing zeros (``12.5``, ``-3``, ``0.0001``)."""
    text = f"{float(value):.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def encode_line(text: str) -> bytes:
    """A line command as bytes with its ``\\n``; rejects real-time bytes, line breaks and lines
    longer than GRBL's buffer (ValueError: a programming error, never operator input)."""
    if any(ch in text for ch in "\r\n") or any(ord(ch) in REALTIME_BYTES for ch in text):
        raise ValueError(f"a GRBL line command must not contain line breaks or real-time bytes: {text!r}")
    if len(text) >= MAX_LINE:
        raise ValueError(f"GRBL line longer than {MAX_LINE - 1} characters: {text!r}")
    return text.encode("ascii") + b"\n"


def encode_move(target: Mapping[str, float], feed: float | None = None) -> bytes:
    """``G0 X.. Y..`` (rapid, at the controller's max rates) when ``feed`` is None, else
    ``G1 X.. Y.. F<feed>`` (units/min). Distances are interpreted per the modal G90/G91."""
    if not target:
        raise ValueError("a move needs at least one axis")
    words = []
    for axis, value in target.items():
        if axis not in AXIS_LETTERS:
            raise ValueError(f"unknown GRBL axis {axis!r}")
        words.append(f"{axis}{format_number(value)}")
    if feed is None:
        return encode_line("G0 " + " ".join(words))
    return encode_line("G1 " + " ".join(words) + f" F{format_number(feed)}")


def decode_words(line: str) -> list[tuple[str, float]]:
    """Split a G-code line into ``(letter, value)`` words, comments removed (used by the emulator).

    Raises ValueError with GRBL's error code as ``args[1]`` (1: letter missing, 2: bad number).
    """
    text = re.sub(r"\(.*?\)", "", line.split(";", 1)[0]).replace(" ", "").upper()
    words = []
    i = 0
    while i < len(text):
        letter = text[i]
        if not letter.isalpha():
            raise ValueError(f"expected a letter at {text[i:]!r}", 1)
        m = re.match(_NUM, text[i + 1 :])
        if not m:
            raise ValueError(f"expected a number after {letter!r}", 2)
        words.append((letter, float(m.group(0))))
        i += 1 + m.end()
    return words
