"""A :class:`~devices.base.Rig` driven by a GRBL controller over serial.

Homing is ``$H``; every move is an absolute ``G0``/``G1`` (the rig sets ``G21 G90`` after each
controller reset), so a move whose ``ok`` was lost can be re-sent safely and its target checked
against the soft limits before it leaves the host. ``G91`` is never sent: a relative move
repeated by a retry would move twice. After each move the rig polls ``?`` until the controller
reports ``Idle`` at the target. :meth:`GrblRig.stop` sends a feed hold ``!``, waits for the
deceleration and sends a soft reset ``\\x18``; GRBL keeps its position when the hold had
completed (and raises ``ALARM:3``, position lost, when it had not).

Documented end states of failures:

- reply lost or garbled: the command is retried (``retries``); then :class:`DeviceTimeout` /
  :class:`DeviceProtocolError`, the rig stays open;
- ``ALARM:N``: :class:`RigAlarm`; the rig stays open, ``homed`` is False when the alarm loses the
  position, and every move is refused until :meth:`home` (which soft-resets first if needed);
- lost connection: :class:`DeviceError`, the rig is closed (:class:`NotConnected` afterwards);
- a move not finished within its time budget: the rig is stopped, then :class:`DeviceTimeout`;
- :meth:`stop` during a move: the moving thread gets :class:`Cancelled`; during homing: the
  homing thread gets :class:`RigAlarm` (``ALARM:6``, homing reset) and the rig is not homed.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator

from labtool.errors import Cancelled, DeviceError, DeviceTimeout, RigAlarm

from ..axes import AxisConfig, RigStatus
from ..base import Rig
from . import protocol as p
from .codes import CRITICAL_ALARMS, POSITION_LOST_ALARMS
from .connection import GrblConnection

_IDLE_GRACE_S = 0.25


class GrblRig(Rig):
    """A 1- to 3-axis rig on a GRBL controller.

    Parameters
    ----------
    port: serial device path or pyserial URL.
    axes: the axes (letters X/Y/Z), soft limits, max feeds and home positions.
    timeout_s, retries, baudrate, startup_timeout_s, trace: see :class:`GrblConnection`.
    homing_timeout_s: how long ``$H`` may take.
    move_timeout_margin_s: added to 1.5x the move's nominal duration to give its time budget.
    poll_interval_s: status polling period while waiting for ``Idle``.
    hold_settle_s: time between feed hold and soft reset in :meth:`stop`.
    feed: default feed (units/min) of moves; None = rapid (``G0``, the controller's max rates).
    """

    def __init__(
        self,
        port: str,
        axes: tuple[AxisConfig, ...],
        *,
        name: str | None = None,
        baudrate: int = 115200,
        timeout_s: float = 1.0,
        retries: int = 2,
        startup_timeout_s: float = 3.0,
        homing_timeout_s: float = 60.0,
        move_timeout_margin_s: float = 5.0,
        poll_interval_s: float = 0.02,
        hold_settle_s: float = 0.2,
        feed: float | None = None,
        trace: str | None = None,
        require_homing: bool = True,
    ) -> None:
        super().__init__(name or f"grbl:{port}", axes, require_homing=require_homing)
        self.connection = GrblConnection(
            port,
            baudrate=baudrate,
            timeout_s=timeout_s,
            retries=retries,
            startup_timeout_s=startup_timeout_s,
            trace=trace,
        )
        self.homing_timeout_s = homing_timeout_s
        self.move_timeout_margin_s = move_timeout_margin_s
        self.poll_interval_s = poll_interval_s
        self.hold_settle_s = hold_settle_s
        self.default_feed = feed
        self.alarm: int | None = None
        self._needs_reset = False
        self._modal_resets = -1
        self._resets_before_stop = 0

    # -- Device -----------------------------------------------------------------------------
    def _do_open(self) -> None:
        self.connection.open()
        self.homed = False
        self._needs_reset = False
        self.alarm = None
        try:
            self.connection.status()  # the controller answers status queries
        except BaseException:
            self.connection.close()
            raise

    def _do_close(self) -> None:
        self.connection.close()

    # -- Rig --------------------------------------------------------------------------------
    def _do_home(self, timeout_s: float | None) -> dict[str, float]:
        with self._guard():
            if self._needs_reset:
                self.connection.realtime(p.SOFT_RESET)
                self.connection.wait_welcome(self.connection.startup_timeout_s)
                self._needs_reset = False
            try:
                self.connection.command(
                    p.HOME, timeout_s=timeout_s or self.homing_timeout_s, retry_safe=False
                )
            except DeviceTimeout:
                st = self.connection.status()  # the ok may have been lost: did homing complete?
                if st.state != "Idle" or not self._at(st.position, {a.name: a.home for a in self.axes}):
                    raise
                self.connection.note("$H: reply lost, but the controller is idle at home")
            self.alarm = None
            self._set_modal()
            return self._axes_of(self.connection.status())

    def _do_move_to(
        self, target: dict[str, float], feed: float | None, timeout_s: float | None, generation: int
    ) -> dict[str, float]:
        def aborted() -> bool:
            return self._stopped_since(generation)

        with self._guard(generation):
            st = self.connection.status()
            if st.state == "Alarm":
                raise RigAlarm(f"rig {self.name} is in the alarm state", advice="home the rig first")
            if self.connection.resets_seen != self._modal_resets:
                self._set_modal()
            start = self._axes_of(st)
            feed = self.default_feed if feed is None else feed
            if feed is not None:
                feed = min(feed, *(self.axis(n).max_feed for n in target))
            line = p.encode_move(target, feed).decode().strip()
            self.connection.command(line, abort=aborted)
            budget = timeout_s or 1.5 * self._duration(start, target, feed) + self.move_timeout_margin_s
            t_sent = time.monotonic()
            deadline = t_sent + budget
            while True:
                st = self.connection.status()
                pos = self._axes_of(st)
                if aborted():
                    raise Cancelled(f"rig {self.name}: the move to {target} was stopped near {pos}")
                if st.state == "Alarm":
                    raise RigAlarm(f"rig {self.name} went into the alarm state during the move to {target}")
                if st.state == "Idle":
                    if self._at(pos, target):
                        return pos
                    # a controller may still report Idle for a moment before the motion starts
                    if time.monotonic() - t_sent > _IDLE_GRACE_S:
                        raise DeviceError(f"rig {self.name} stopped at {pos} before reaching {target}")
                if time.monotonic() > deadline:
                    self._do_stop()
                    self._after_stop()
                    raise DeviceTimeout(
                        f"rig {self.name}: the move to {target} did not finish within {budget:.1f} s "
                        f"(state {st.full_state}, at {pos}); the rig was stopped"
                    )
                time.sleep(self.poll_interval_s)

    def _do_status(self) -> RigStatus:
        with self._guard():
            st = self.connection.status()
        return RigStatus(st.full_state, self._axes_of(st))

    def _do_stop(self) -> None:
        # called by Rig.stop under _stop_lock, together with the stop counter's change
        self._resets_before_stop = self.connection.resets_seen
        try:
            self.connection.realtime(p.FEED_HOLD)
            time.sleep(self.hold_settle_s)
            self.connection.realtime(p.SOFT_RESET)
        except DeviceError:
            if not self.connection.is_open:
                self._mark_lost()
            raise

    def _after_stop(self) -> None:
        """In the stopped move's thread: wait until the stop sequence is sent, then read up to the
        controller's banner, so the next command starts on a clean line."""
        with self._stop_lock:
            pass
        if self.connection.resets_seen > self._resets_before_stop:
            return  # the banner was read already
        try:
            self.connection.wait_welcome(self.connection.startup_timeout_s)
        except DeviceTimeout:
            self.connection.note("no banner after the stop's soft reset")

    # -- helpers ----------------------------------------------------------------------------
    @contextlib.contextmanager
    def _guard(self, generation: int | None = None) -> Iterator[None]:
        """Keep the rig's state consistent with the failure being raised."""
        try:
            yield
        except RigAlarm as exc:
            a = self.connection.last_alarm
            if a is not None and a.code in POSITION_LOST_ALARMS:
                self.homed = False
            if a is not None:
                self.alarm = a.code
                self._needs_reset = self._needs_reset or a.code in CRITICAL_ALARMS
            if generation is not None and self._stopped_since(generation):
                self._after_stop()
                raise Cancelled(f"rig {self.name}: move stopped ({exc.message})") from exc
            raise
        except Cancelled:
            self._after_stop()
            raise
        except DeviceError:
            if not self.connection.is_open:
                self.homed = False
                self._mark_lost()
            raise

    def _set_modal(self) -> None:
        self.connection.command(p.ABSOLUTE_MM)
        self._modal_resets = self.connection.resets_seen

    def _axes_of(self, st: p.Status) -> dict[str, float]:
        pos = st.position
        missing = [a.name for a in self.axes if a.name not in pos]
        if missing:
            raise DeviceError(f"rig {self.name}: the status report lacks the axes {missing}")
        return {a.name: pos[a.name] for a in self.axes}

    def _at(self, pos: dict[str, float], target: dict[str, float]) -> bool:
        return all(abs(pos[n] - v) <= max(self.axis(n).resolution, 1e-3) + 1e-9 for n, v in target.items())

    def _duration(self, start: dict[str, float], target: dict[str, float], feed: float | None) -> float:
        """Nominal move time in s at ``feed`` or the axes' max feeds."""
        t = max(abs(v - start[n]) / self.axis(n).max_feed for n, v in target.items())
        if feed is not None:
            t = max(t, sum((v - start[n]) ** 2 for n, v in target.items()) ** 0.5 / feed)
        return 60.0 * t
