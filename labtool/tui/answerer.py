"""The TUI's :class:`~labtool.recipe.context.Answerer`: the engine thread asks, the operator answers.

:meth:`TuiAnswerer.answer` runs ON THE ENGINE THREAD. It hands the prompt to the UI (a callback
that posts a message, which is thread-safe) together with a :class:`PendingAnswer`, then blocks
until the UI resolves it or the run's cancel event is set; a cancelled run raises
:class:`~labtool.errors.Cancelled`, so the engine ends the step as ``cancelled`` and the session
stays resumable.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from ..errors import Cancelled
from ..recipe import events as ev


class PendingAnswer:
    """One prompt waiting for the operator. Resolved once, from any thread."""

    def __init__(self, prompt: ev.Prompt) -> None:
        self.prompt = prompt
        self._done = threading.Event()
        self._value: Any = None
        self._source = "operator"
        self._cancelled = False
        self._lock = threading.Lock()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def resolve(self, value: Any, source: str = "operator") -> bool:
        """Give the answer; False if the prompt was already answered or withdrawn."""
        with self._lock:
            if self._done.is_set():
                return False
            self._value, self._source = value, source
            self._done.set()
            return True

    def withdraw(self) -> bool:
        """No answer will come (the operator stopped the run); the engine gets :class:`Cancelled`."""
        with self._lock:
            if self._done.is_set():
                return False
            self._cancelled = True
            self._done.set()
            return True

    def wait(self, cancel: threading.Event, poll_s: float = 0.05) -> tuple[Any, str]:
        """Block until resolved; raise :class:`Cancelled` if withdrawn or ``cancel`` is set."""
        while not self._done.wait(poll_s):
            if cancel.is_set():
                self.withdraw()
                break
        if self._cancelled:
            raise Cancelled(f"prompt {self.prompt.step}.{self.prompt.key} withdrawn: the run was stopped")
        return self._value, self._source


class TuiAnswerer:
    """Answers prompts through the UI: ``ask(pending)`` must hand the :class:`PendingAnswer` to the
    UI thread (e.g. ``lambda p: screen.post_message(PromptRequest(p))``); ``cancel`` is the
    run's cancel event (the worker's ``cancelled_event``)."""

    def __init__(self, ask: Callable[[PendingAnswer], None], cancel: threading.Event) -> None:
        self._ask = ask
        self.cancel = cancel
        self.pending: PendingAnswer | None = None

    def answer(self, prompt: ev.Prompt) -> tuple[Any, str]:
        if self.cancel.is_set():
            raise Cancelled(f"prompt {prompt.step}.{prompt.key}: the run was stopped")
        pending = PendingAnswer(prompt)
        self.pending = pending
        try:
            self._ask(pending)
            return pending.wait(self.cancel)
        finally:
            self.pending = None
