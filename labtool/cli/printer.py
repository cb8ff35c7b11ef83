"""The headless face of the recipe engine: events to terminal lines (rich on a TTY, plain
otherwise) and a final summary table."""

from __future__ import annotations

import sys
import threading
from typing import Any

from ..recipe import events as ev


class HeadlessPrinter:
    """Subscribes to engine events and prints them to ``stream`` (stderr by default)."""

    def __init__(self, stream=None, *, quiet: bool = False) -> None:
        from rich.console import Console

        self.stream = stream or sys.stderr
        self.console = Console(file=self.stream, highlight=False)
        self.tty = self.console.is_terminal
        self.quiet = quiet
        self._lock = threading.Lock()
        self._progress = None
        self._task = None
        self.result: dict[str, Any] | None = None
        self.rejected: list[tuple[str, int, str]] = []
        self.warnings: list[str] = []
        self.steps: list[tuple[str, str, str]] = []

    def __call__(self, e: ev.Event) -> None:
        with self._lock:
            self._handle(e)

    def _line(self, text: str) -> None:
        if self._progress is not None:
            self._progress.console.print(text, highlight=False, markup=False)
        else:
            self.console.print(text, highlight=False, markup=False)

    def _start_bar(self, title: str) -> None:
        if not self.tty or self.quiet:
            return
        from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            TaskProgressColumn(),
            TimeRemainingColumn(),
            TextColumn("{task.fields[msg]}"),
            console=self.console,
            transient=True,
        )
        self._progress.start()
        self._task = self._progress.add_task(title, total=1.0, msg="")

    def _stop_bar(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def _handle(self, e: ev.Event) -> None:
        if isinstance(e, ev.RunStart):
            verb = "resuming" if e.resumed else "running"
            self._line(f"{verb} {e.recipe} on profile {e.profile} (seed {e.seed}); session {e.session}")
        elif isinstance(e, ev.StepStart):
            if e.skipped:
                self._line(f"[{e.index + 1}] {e.title}: done in an earlier run, skipped")
            else:
                self._line(f"[{e.index + 1}] {e.title}")
                self._start_bar(e.title)
        elif isinstance(e, ev.StepStop):
            self._stop_bar()
            self.steps.append((e.step, e.status, e.reason))
            if e.status not in ("done", "skipped"):
                self._line(f"    {e.status}: {e.reason}")
        elif isinstance(e, ev.Instruction):
            if not self.quiet:
                self._line(f"    {e.text}")
        elif isinstance(e, ev.Answer):
            if not self.quiet:
                self._line(f"    {e.key} = {e.value} ({e.source})")
        elif isinstance(e, ev.FrameCaptured):
            if not self.tty and not self.quiet:
                self._line(f"    frame {e.index + 1}/{e.count} captured")
        elif isinstance(e, ev.ViewRejected):
            self.rejected.append((e.step, e.index, e.reason))
            self._line(f"    view {e.index + 1} rejected: {e.reason}")
        elif isinstance(e, ev.Progress):
            if self._progress is not None:
                self._progress.update(self._task, completed=e.fraction, msg=e.message)
            elif not self.quiet and not self.tty and e.fraction >= 1.0:
                self._line(f"    {e.message}")
        elif isinstance(e, ev.Warning):
            self.warnings.append(e.text)
            self._line(f"    warning: {e.text}")
        elif isinstance(e, ev.Result):
            self.result = e.data
        elif isinstance(e, ev.Error):
            self._line(f"    error: {e.text}")
        elif isinstance(e, ev.RunStop):
            self._stop_bar()

    def summary(self, stop: ev.RunStop) -> None:
        """The final table: step states, the camera model, rejected views."""
        from rich.table import Table

        t = Table(title=f"run {stop.exit_status}", show_edge=False)
        t.add_column("step")
        t.add_column("state")
        t.add_column("note")
        for step, status, reason in self.steps:
            t.add_row(step, status, reason)
        self.console.print(t)
        if self.result:
            from .report import print_result

            print_result(self.result, self.console)
        if stop.session:
            self.console.print(f"session: {stop.session}", highlight=False)
