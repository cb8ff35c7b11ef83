"""The recipe engine: runs a recipe's steps in order against a device set, emitting events.

The engine is synchronous and UI-free: a frontend runs :meth:`Engine.run` in a worker thread and
subscribes to the events; cancellation is a :class:`threading.Event` set from any thread. Steps
already ``done`` in the session (an interrupted run being resumed) are skipped; a capture step
continues after the frames already stored.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable
from typing import Any

from ..errors import Cancelled, LabtoolError, RecipeError
from ..session import Session
from . import events as ev
from .context import Answerer, HeadlessAnswerer, RunContext
from .schema import RUNNABLE_KINDS, Recipe
from .steps import RUNNERS

Subscriber = Callable[[ev.Event], None]


class Engine:
    """Runs ``recipe`` in ``session`` with ``devices`` (a ``devices.factory.DeviceSet``, opened
    by the caller, or None for recipes that need no devices).

    After :meth:`run`, ``error`` holds the :class:`LabtoolError` that failed the run, if any.

    ``finish`` is called once every step is done, with the session already marked ``done`` and
    before the final :class:`~labtool.recipe.events.RunStop` (the runner writes the recording
    there). If it raises a :class:`LabtoolError` the run ends ``fail`` with that error and the
    session ``failed`` (resuming it calls ``finish`` again); any other exception marks the session
    ``failed`` and propagates (a bug).
    """

    def __init__(
        self,
        recipe: Recipe,
        session: Session,
        devices: Any = None,
        *,
        answerer: Answerer | None = None,
        cancel: threading.Event | None = None,
        subscribers: list[Subscriber] | None = None,
        resumed: bool = False,
        finish: Callable[[], None] | None = None,
    ) -> None:
        self.recipe = recipe
        self.finish = finish
        self.session = session
        self.devices = devices
        self.answerer = answerer or HeadlessAnswerer()
        self.cancel = cancel or threading.Event()
        self.subscribers: list[Subscriber] = list(subscribers or [])
        self.resumed = resumed
        self.run_uid = uuid.uuid4().hex[:12]
        self.error: LabtoolError | None = None
        self.events: list[ev.Event] = []

    def subscribe(self, fn: Subscriber) -> None:
        self.subscribers.append(fn)

    def emit(self, event: ev.Event) -> None:
        self.events.append(event)
        for fn in self.subscribers:
            fn(event)

    def run(self) -> ev.RunStop:
        """Run every step; returns the final :class:`RunStop` (never raises a LabtoolError)."""
        s = self.session
        self.emit(
            ev.RunStart(
                run_uid=self.run_uid,
                recipe=self.recipe.recipe.name,
                profile=s.data["profile"],
                session=str(s.root),
                seed=s.seed,
                steps=tuple(st.id for st in self.recipe.steps),
                versions=s.data["versions"],
                resumed=self.resumed,
            )
        )
        s.set_status("running")
        ctx = RunContext(
            recipe=self.recipe,
            session=s,
            devices=self.devices,
            run_uid=self.run_uid,
            emit=self.emit,
            answerer=self.answerer,
            cancel=self.cancel,
        )
        for i, step in enumerate(self.recipe.steps):
            if s.step_state(step.id).get("state") == "done":
                self.emit(
                    ev.StepStart(
                        run_uid=self.run_uid,
                        step=step.id,
                        kind=step.kind,
                        title=step.title or step.kind,
                        index=i,
                        skipped=True,
                    )
                )
                self.emit(
                    ev.StepStop(
                        run_uid=self.run_uid, step=step.id, status="skipped", reason="done in an earlier run"
                    )
                )
                continue
            ctx.step_id = step.id
            ctx._t0 = 0.0
            self.emit(
                ev.StepStart(
                    run_uid=self.run_uid, step=step.id, kind=step.kind, title=step.title or step.kind, index=i
                )
            )
            s.set_step(step.id, "running")
            try:
                if step.kind not in RUNNABLE_KINDS:
                    raise RecipeError(
                        f"step {step.id}: the step kind {step.kind!r} cannot run yet in this labtool"
                    )
                ctx.check_cancel()
                info = RUNNERS[step.kind](ctx, step)
            except Cancelled as exc:
                s.set_step(step.id, "cancelled", reason=str(exc))
                self.emit(
                    ev.StepStop(run_uid=self.run_uid, step=step.id, status="cancelled", reason=str(exc))
                )
                return self._stop("abort", str(exc))
            except LabtoolError as exc:
                self.error = exc
                s.set_step(step.id, "failed", reason=str(exc))
                self.emit(
                    ev.Error(run_uid=self.run_uid, step=step.id, text=str(exc), error_type=type(exc).__name__)
                )
                self.emit(ev.StepStop(run_uid=self.run_uid, step=step.id, status="failed", reason=str(exc)))
                return self._stop("fail", str(exc))
            except Exception as exc:  # a bug: keep the store consistent and resumable, then report it
                s.set_step(step.id, "failed", reason=f"internal error: {exc!r}")
                self._stop("fail", f"internal error in step {step.id}: {exc!r}")
                raise
            s.set_step(step.id, "done", **info)
            self.emit(ev.StepStop(run_uid=self.run_uid, step=step.id, status="done"))
        return self._complete()

    def _complete(self) -> ev.RunStop:
        """Every step is done: mark the session done, run ``finish``, stop."""
        self.session.set_status("done")
        if self.finish is None:
            return self._stop("success", "")
        try:
            self.finish()
        except LabtoolError as exc:
            self.error = exc
            self.emit(ev.Error(run_uid=self.run_uid, step="", text=str(exc), error_type=type(exc).__name__))
            return self._stop("fail", str(exc))
        except Exception as exc:  # a bug: the session must not stay "done" without its outputs
            self._stop("fail", f"internal error after the last step: {exc!r}")
            raise
        return self._stop("success", "", store=False)  # stored before finish: the recording is newer

    def _stop(self, status: str, reason: str, *, store: bool = True) -> ev.RunStop:
        """Emit the final event; ``store``: also set the session's status (``done``, ``cancelled``,
        ``failed``)."""
        if store:
            self.session.set_status(
                {"success": "done", "abort": "cancelled", "fail": "failed"}[status], reason
            )
        stop = ev.RunStop(
            run_uid=self.run_uid, exit_status=status, reason=reason, session=str(self.session.root)
        )
        self.emit(stop)
        return stop
