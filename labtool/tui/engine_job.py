"""One recipe run for the TUI, executed in a Textual thread worker.

:class:`EngineJob` is what the run screen's worker calls: it opens or resumes the session
through :mod:`labtool.runner` (the same flow as the headless CLI), shares the camera with the
live preview, answers prompts through :class:`~labtool.tui.answerer.TuiAnswerer`, and turns
every engine event into a message for the screen. It never touches a widget: ``post`` is the
screen's thread-safe ``post_message``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

from textual.message import Message

from ..errors import LabtoolError
from ..recipe import events as ev
from .answerer import TuiAnswerer
from .live import SharedCamera, share_camera
from .messages import DevicesReady, EngineEvent, EngineProgress, PromptRequest, RunFinished


@dataclass
class EngineJob:
    """A run of ``recipe_path`` in a new session under ``config.session_dir``, or of the session
    ``resume``; ``config`` is the app's :class:`~labtool.tui.app.TuiConfig`.

    ``preview_stop``/``preview_enabled`` are set/cleared on the engine thread when the run stops,
    so the live preview is quiet before the devices close.
    """

    config: Any
    post: Callable[[Message], Any]
    recipe_path: Path | None = None
    resume: Path | None = None
    preview_stop: threading.Event = field(default_factory=threading.Event)
    preview_enabled: threading.Event = field(default_factory=threading.Event)

    def run(self, cancel: threading.Event) -> None:
        """Run to the end (call on a worker thread); always posts one :class:`RunFinished`."""
        try:
            outcome = self._run(cancel)
        except LabtoolError as exc:
            self.preview_stop.set()
            self.post(RunFinished(error=str(exc)))
            return
        except Exception as exc:  # a bug: report it, keep the app (and the stored frames) alive
            self.preview_stop.set()
            self.post(RunFinished(error=f"internal error ({type(exc).__name__}: {exc})"))
            raise
        self.post(RunFinished(outcome))

    def _run(self, cancel: threading.Event) -> Any:
        from .. import runner
        from ..session import Session

        cfg = self.config
        if self.resume is not None:
            stored = Session.open(self.resume).data.get("profile")
            same = runner.profile_name(cfg.profile) == stored
            plan = runner.resume_session(self.resume, cfg.profile if same else None)
        else:
            plan = runner.new_session(
                self.recipe_path, cfg.session_dir, cfg.profile, seed=cfg.seed, sim_scale=cfg.sim_scale,
                command="labtool tui",
            )  # fmt: skip
        devs = runner.build_run_devices(plan)
        camera = share_camera(devs)
        return runner.run_recipe(
            plan,
            answerer=TuiAnswerer(lambda p: self.post(PromptRequest(p)), cancel),
            subscribers=[partial(self._forward, camera)],
            cancel=cancel,
            devices=devs,
            record=cfg.record,
            on_devices=partial(self._devices_open, camera),
        )

    def _devices_open(self, camera: SharedCamera | None, devs: Any) -> None:
        """On the engine thread, once the devices are open: hand them to the screen."""
        size = None
        if camera is not None:
            try:
                size = tuple(camera.resolution)
            except LabtoolError:
                size = None
        self.post(DevicesReady((devs, camera, size)))

    def _forward(self, camera: SharedCamera | None, event: ev.Event) -> None:
        """The engine's subscriber (engine thread): events become messages."""
        if isinstance(event, ev.RunStop):  # quiet the preview before the devices close
            self.preview_stop.set()
            self.preview_enabled.clear()
            if camera is not None:
                camera.quiesce()
        self.post(EngineProgress(event) if isinstance(event, ev.Progress) else EngineEvent(event))
