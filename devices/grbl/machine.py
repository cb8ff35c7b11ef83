"""A GRBL 1.1 controller as a state machine, with time passed in explicitly (no I/O, no clock).

It models what a host can observe: ``ok``/``error:N`` replies, the planner (moves queue and run
one after another at their feed, positions interpolated linearly in time), status reports,
homing (``$H`` answers ``ok`` when the cycle ends), unlock (``$X``), machine travel limits
(a target outside gives ``ALARM:2``), feed hold / cycle start / soft reset and alarms. As in GRBL,
a hard or soft limit alarm blocks every line until a soft reset, and the machine starts locked in
the alarm state when homing is enabled.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from . import protocol as p
from .codes import CRITICAL_ALARMS

_UNLOCK_MSG = "[MSG:'$H'|'$X' to unlock]"


@dataclass(frozen=True)
class MachineAxis:
    """An axis of the emulated machine: travel ``[min, max]``, ``max_rate`` (units/min, GRBL's
    ``$110``...), position after homing ``home``."""

    name: str
    min: float
    max: float
    max_rate: float
    home: float = 0.0


@dataclass
class _Segment:
    target: dict[str, float]
    duration: float  # seconds of machine time (already divided by the speedup)


class GrblMachine:
    """The controller's state. All methods take ``now`` (seconds on any monotonic clock) and
    return the lines the controller sends in reply, without line endings."""

    def __init__(
        self,
        axes: Sequence[MachineAxis],
        *,
        speedup: float = 1.0,
        homing_required: bool = True,
        version: str = "1.1h",
        hold_decel_s: float = 0.02,
    ) -> None:
        self.axes = {a.name: a for a in axes}
        for name in "XYZ":  # GRBL always has X, Y and Z; unconfigured axes have a wide travel
            self.axes.setdefault(name, MachineAxis(name, -1000.0, 1000.0, 1000.0))
        self.speedup = float(speedup)
        self.homing_required = homing_required
        self.version = version
        self.hold_decel_s = hold_decel_s
        self.pos = {n: 0.0 for n in self.axes}
        self.state = "Alarm" if homing_required else "Idle"
        self.alarm: int | None = None
        self.critical = False  # waiting for a soft reset
        self.homed = False
        self.targets: list[dict[str, float]] = []  # every motion target received (machine coords)
        self._reset_modal()
        self._planner: deque[_Segment] = deque()
        self._seg_start: dict[str, float] = {}
        self._seg_t0 = 0.0
        self._seg_duration = 0.0
        self._hold_until = 0.0
        self._homing_until: float | None = None
        self._pending: deque[str] = deque()
        self._outbox: list[str] = []  # lines produced while advancing, not yet returned

    # -- state ------------------------------------------------------------------------------
    def _reset_modal(self) -> None:
        self.absolute = True
        self.inches = False
        self.feed: float | None = None

    @property
    def moving(self) -> bool:
        return self.state in ("Run", "Hold:1", "Home")

    def banner(self) -> list[str]:
        out = ["", f"Grbl {self.version} ['$' for help]"]
        return [*out, _UNLOCK_MSG] if self.state == "Alarm" else out

    def position(self, now: float) -> dict[str, float]:
        """Machine position (axis units) at ``now``, interpolated during a move."""
        self._advance(now)
        if self.state == "Run" and self._seg_duration > 0:
            f = min(1.0, (now - self._seg_t0) / self._seg_duration)
            seg = self._planner[0]
            return {n: self._seg_start[n] + f * (seg.target[n] - self._seg_start[n]) for n in self.pos}
        return dict(self.pos)

    def time_to_idle(self, now: float) -> float:
        """Seconds until the queued motion ends (0 when idle)."""
        self._advance(now)
        if self.state == "Home":
            return max(0.0, (self._homing_until or now) - now)
        if not self._planner:
            return 0.0
        rest = sum(s.duration for s in list(self._planner)[1:])
        return max(0.0, self._seg_t0 + self._seg_duration - now) + rest

    def status(self, now: float) -> str:
        pos = self.position(now)
        feed = 0 if self.state != "Run" else int(self.feed or 0)
        xyz = ",".join(f"{pos[n]:.3f}" for n in "XYZ")
        return f"<{self.state}|MPos:{xyz}|FS:{feed},0>"

    # -- time -------------------------------------------------------------------------------
    def tick(self, now: float) -> list[str]:
        """Advance the machine to ``now``; returns the lines it sent on the way (a deferred ``ok``,
        replies to lines that were waiting) and not yet returned by another call."""
        self._advance(now)
        return self._take()

    def _take(self) -> list[str]:
        out, self._outbox = self._outbox, []
        return out

    def _advance(self, now: float) -> None:
        out = self._outbox
        if self.state == "Home" and self._homing_until is not None and now >= self._homing_until:
            self.pos.update({n: a.home for n, a in self.axes.items()})
            self.state, self.alarm, self.homed, self._homing_until = "Idle", None, True, None
            out.append("ok")
        if self.state == "Hold:1" and now >= self._hold_until:
            self.state = "Hold:0"
        while self.state == "Run" and now >= self._seg_t0 + self._seg_duration:
            seg = self._planner.popleft()
            self.pos = dict(seg.target)
            if not self._planner:
                self.state = "Idle"
                break
            self._start_segment(self._seg_t0 + self._seg_duration)
        while self._pending and self.state != "Home" and not self.critical:
            out += self._process(self._pending.popleft(), now)

    def _start_segment(self, t0: float) -> None:
        self._seg_start = dict(self.pos)
        self._seg_t0 = t0
        self._seg_duration = self._planner[0].duration

    # -- real-time commands -----------------------------------------------------------------
    def realtime(self, byte: int, now: float) -> list[str]:
        """Handle one real-time byte (``?``, ``!``, ``~``, ``\\x18``)."""
        self._advance(now)
        return self._take() + self._realtime(byte, now)

    def _realtime(self, byte: int, now: float) -> list[str]:
        if byte == p.STATUS_QUERY[0]:
            return [self.status(now)]
        if byte == p.FEED_HOLD[0]:
            if self.state == "Run":
                self.pos = self.position(now)
                self._seg_duration = self._remaining(now)
                self._seg_start, self._seg_t0 = dict(self.pos), now
                self.state, self._hold_until = "Hold:1", now + self.hold_decel_s
            return []
        if byte == p.CYCLE_START[0]:
            if self.state == "Hold:0":
                self.state = "Run"
                self._seg_t0 = now
            return []
        if byte == p.SOFT_RESET[0]:
            return self.reset(now)
        return []

    def _remaining(self, now: float) -> float:
        done = min(1.0, (now - self._seg_t0) / self._seg_duration) if self._seg_duration else 1.0
        return (1.0 - done) * self._seg_duration

    def reset(self, now: float) -> list[str]:
        """Soft reset: abort motion (``ALARM:3`` if it was moving), clear the planner and the
        modal state, print the banner."""
        out: list[str] = []
        if self.state in ("Run", "Hold:1", "Jog"):
            self.pos = self.position(now)
            self._set_alarm(3)
            out.append("ALARM:3")
        elif self.state == "Home":
            self._set_alarm(6)
            out.append("ALARM:6")
        self._planner.clear()
        self._pending.clear()
        self._homing_until = None
        self.critical = False
        self._reset_modal()
        if self.state != "Alarm":
            self.state = "Idle"
        return out + self.banner()

    def trip_alarm(self, code: int, now: float) -> list[str]:
        """An alarm raised by the machine itself (e.g. a hard limit switch, ``code`` 1): motion
        halts where it is."""
        self.pos = self.position(now)
        self._planner.clear()
        self._set_alarm(code)
        out = [f"ALARM:{code}", "[MSG:Reset to continue]"] if self.critical else [f"ALARM:{code}"]
        return self._take() + out

    def _set_alarm(self, code: int) -> None:
        self.state, self.alarm = "Alarm", code
        self.critical = code in CRITICAL_ALARMS
        if code != 2:
            self.homed = False

    # -- line commands ----------------------------------------------------------------------
    def line(self, text: str, now: float) -> list[str]:
        """Handle one received line command."""
        self._advance(now)
        if self.state == "Home" or self.critical or self._pending:
            self._pending.append(text)  # GRBL does not read its buffer while homing or locked
            return self._take()
        out = self._process(text, now)
        return self._take() + out

    def _process(self, text: str, now: float) -> list[str]:
        s = text.strip()
        if not s:
            return ["ok"]
        if s.startswith("$"):
            return self._system(s, now)
        if self.state == "Alarm":
            return ["error:9"]
        try:
            words = p.decode_words(s)
        except ValueError as exc:
            return [f"error:{exc.args[1]}"]
        return self._gcode(words, now)

    def _system(self, s: str, now: float) -> list[str]:
        cmd = s.upper()
        if cmd == "$H":
            if self.state not in ("Idle", "Alarm"):
                return ["error:8"]
            # seek at half the max rate; minutes -> s, plus 0.5 s to locate the switches
            t = max(abs(self.pos[n] - a.home) / (a.max_rate / 2.0) for n, a in self.axes.items())
            self.state, self._homing_until = "Home", now + (0.5 + 60.0 * t) / self.speedup
            return []  # "ok" when the cycle ends (tick)
        if cmd == "$X":
            if self.state == "Alarm":
                self.state, self.alarm = "Idle", None
                return ["[MSG:Caution: Unlocked]", "ok"]
            return ["ok"]
        if cmd == "$$":
            out = ["$20=1", "$22=1" if self.homing_required else "$22=0"]
            for i, n in enumerate("XYZ"):
                a = self.axes[n]
                out += [f"$11{i}={a.max_rate:.3f}", f"$13{i}={a.max - a.min:.3f}"]
            return [*out, "ok"]
        if cmd == "$I":
            return [f"[VER:{self.version}.labtool-emulator:]", "[OPT:V,15,128]", "ok"]
        if cmd == "$G":
            modes = f"G{0 if self.feed is None else 1} G54 G17 {'G20' if self.inches else 'G21'} "
            modes += f"{'G90' if self.absolute else 'G91'} G94 M5 M9 T0 F{self.feed or 0:g} S0"
            return [f"[GC:{modes}]", "ok"]
        return ["error:3"]

    def _gcode(self, words: list[tuple[str, float]], now: float) -> list[str]:
        letters = [w[0] for w in words if w[0] != "G"]
        if len(set(letters)) != len(letters):
            return ["error:25"]
        motion: int | None = None
        absolute, inches, feed = self.absolute, self.inches, self.feed
        axes: dict[str, float] = {}
        for letter, value in words:
            if letter == "G":
                if value in (0, 1):
                    if motion is not None:
                        return ["error:21"]
                    motion = int(value)
                elif value in (90, 91):
                    absolute = value == 90
                elif value in (20, 21):
                    inches = value == 20
                else:
                    return ["error:20"]
            elif letter == "F":
                if value <= 0:
                    return ["error:4"]
                feed = value
            elif letter in self.axes:
                axes[letter] = value
            elif letter == "M" and value in (2, 5, 9, 30):
                pass
            else:
                return ["error:20"]
        if axes and motion is None:
            return ["error:31"]
        if motion == 1 and feed is None:
            return ["error:22"]
        scale = 25.4 if inches else 1.0
        self.absolute, self.inches, self.feed = absolute, inches, feed
        if not axes:
            return ["ok"]
        base = self._planner[-1].target if self._planner else self.pos
        target = dict(base)
        for n, v in axes.items():
            target[n] = v * scale if absolute else base[n] + v * scale
        self.targets.append(dict(target))
        if any(not self.axes[n].min <= target[n] <= self.axes[n].max for n in target):
            self.pos = self.position(now)
            return self._soft_limit()
        self._queue(base, target, motion, feed, now)
        return ["ok"]

    def _soft_limit(self) -> list[str]:
        self._planner.clear()
        self._set_alarm(2)
        return ["ALARM:2", "[MSG:Reset to continue]"]

    def _queue(self, base: dict[str, float], target: dict[str, float], motion: int, feed, now: float) -> None:
        times = [abs(target[n] - base[n]) / self.axes[n].max_rate for n in target]
        t = max(times, default=0.0)
        if motion == 1:
            dist = sum((target[n] - base[n]) ** 2 for n in target) ** 0.5
            t = max(t, dist / feed)
        self._planner.append(_Segment(target, 60.0 * t / self.speedup))
        if self.state == "Idle":
            self.state = "Run"
            self._start_segment(now)
