"""The recipe run screen: steps, instructions, prompts, live preview, coverage, views, progress.

The engine runs in a thread worker (:meth:`RunScreen._engine_work`) through
:func:`labtool.runner.run_recipe`; each event comes back as a message (``post_message`` is
thread-safe) and only the handlers here touch widgets. Prompts block the engine thread in the
:class:`~labtool.tui.answerer.TuiAnswerer` until a dialog, the capture key or auto-capture answers
them. The worker's ``cancelled_event`` is the engine's cancel: ``x`` stops the rig at once and
cancels the run, which leaves the session resumable (``s`` resumes it).
"""

from __future__ import annotations

import threading
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from textual import work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import Screen
from textual.widgets import Footer, Header
from textual.worker import Worker, get_current_worker

from ...errors import LabtoolError
from ...recipe import Recipe, load_recipe
from ...recipe import events as ev
from ..answerer import PendingAnswer
from ..autocapture import AutoCapture
from ..data import frame_size, stored_views
from ..engine_job import EngineJob
from ..live import SharedCamera, preview_data, preview_loop
from ..messages import (
    DevicesReady,
    EngineEvent,
    EngineProgress,
    JogDone,
    PreviewData,
    PreviewFailed,
    PreviewFrame,
    PromptRequest,
    RunFinished,
)
from ..widgets.coverage import CoverageMap
from ..widgets.instructions import Instructions
from ..widgets.preview import Preview
from ..widgets.progress import StepProgress
from ..widgets.step_list import LEGEND, StepList, StepRow
from ..widgets.views_table import ViewsTable
from .prompts import ConfirmDialog, dialog_for_prompt

JOG_STEP_DEG = 5.0
"""One press of an arrow key moves the rig's pan or tilt axis by this much (degrees)."""


class RunScreen(Screen[None]):
    """Runs ``recipe_path`` in a new session, or resumes the session ``resume``."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("x", "app.stop", "STOP"),
        Binding("s", "start", "Start/resume"),
        Binding("c", "capture", "Capture"),
        Binding("a", "toggle_auto", "Auto"),
        Binding("left", "jog('pan', -1)", "Jog", key_display="←↑↓→", priority=True),
        Binding("right", "jog('pan', 1)", "Jog", show=False, priority=True),
        Binding("up", "jog('tilt', 1)", "Jog", show=False, priority=True),
        Binding("down", "jog('tilt', -1)", "Jog", show=False, priority=True),
        Binding("v", "toggle_preview", "Preview", show=False),
        Binding("r", "results", "Results"),
        Binding("escape", "leave", "Back"),
    ]

    def __init__(self, recipe_path: Path | None = None, *, resume: Path | None = None) -> None:
        super().__init__()
        self.recipe_path = recipe_path
        self.session_root: Path | None = resume
        self.recipe: Recipe | None = None
        self.load_error = ""
        self.running = False
        self.finished: str = ""  # exit status of the last run
        self.worker: Worker | None = None
        self.devices: Any = None
        self.camera: SharedCamera | None = None
        self.image_size: tuple[int, int] | None = None
        self.pending_capture: PendingAnswer | None = None
        self.dialog: Any = None
        self.auto_capture = True
        self.preview_on = True
        self.autocapture = AutoCapture()
        self.calibration: dict[str, Any] | None = None
        self.outcome: Any = None
        self.events: list[ev.Event] = []
        self._detections: dict[int, tuple[bool, Any]] = {}
        self._preview_enabled = threading.Event()
        self._preview_stop = threading.Event()
        self._step: Any = None
        self._step_state = ""
        self._stopping = False
        self._leave_when_done = False
        self.live_frames: dict[str, int] = {}
        """Live preview frames shown, per step id (the UI kept updating while the step ran)."""

    # -- layout -----------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal(id="run-body"):
            with Vertical(id="run-left"):
                yield StepList(id="steps")
                yield CoverageMap(id="coverage")
                yield ViewsTable(id="views")
            with Vertical(id="run-right"):
                yield Preview(id="preview")
                yield Instructions(id="instructions")
                yield StepProgress(id="progress")
        yield Footer()

    def on_mount(self) -> None:
        cfg = self.app.config
        self.auto_capture = cfg.auto_capture
        self.query_one("#steps").border_title = "steps"
        self.query_one("#coverage").border_title = "coverage"
        self.query_one("#views").border_title = "views"
        self.query_one("#preview").border_title = "preview"
        try:
            if self.session_root is not None:
                from ...recipe import parse_recipe
                from ...session import Session

                s = Session.open(self.session_root)
                self.recipe = parse_recipe(s.recipe_text, str(self.session_root / "recipe.toml"))
                self._show_stored(s)
            else:
                self.recipe, _ = load_recipe(self.recipe_path)
        except LabtoolError as exc:
            self.load_error = str(exc)
            self.app.notify(self.load_error, title="cannot open the recipe", severity="error", timeout=15)
        self._show_plan()
        if self.recipe is not None and self.app.config.autostart:
            self.action_start()

    def _show_plan(self) -> None:
        """The recipe's steps before anything runs (and what pressing ``s`` will do)."""
        title = self.recipe.recipe.title or self.recipe.recipe.name if self.recipe else "no recipe"
        self.title = "labtool"
        self.sub_title = title
        rows = [
            StepRow(st.id, st.title or st.kind, st.kind) for st in (self.recipe.steps if self.recipe else [])
        ]
        if self.session_root is not None:
            from ...session import Session

            try:
                s = Session.open(self.session_root)
                for r in rows:
                    state = s.step_state(r.id).get("state", "pending")
                    r.state = state if state in ("done", "failed", "cancelled") else "pending"
            except LabtoolError:
                pass
        self.query_one(StepList).set_rows(rows)
        ins = self.query_one(Instructions)
        if self.load_error:
            ins.instruct(self.load_error)
        elif not self.running:
            verb = "resume this session" if self.session_root is not None else "start"
            desc = self.recipe.recipe.description if self.recipe else ""
            ins.instruct(desc)
            ins.hint(f"Press s to {verb} (device profile {self.app.profile_label}).")

    # -- starting and stopping ----------------------------------------------------------------
    def action_start(self) -> None:
        if self.running or self.recipe is None:
            return
        self.running = True
        self._stopping = False
        self.finished = ""
        self.events.clear()
        self._preview_stop.clear()
        self.query_one(Instructions).instruct("Starting: opening the devices ...")
        self.query_one(Instructions).hint("")
        job = EngineJob(
            self.app.config,
            self.post_message,
            recipe_path=self.recipe_path,
            resume=self.session_root,
            preview_stop=self._preview_stop,
            preview_enabled=self._preview_enabled,
        )
        self.worker = self.run_worker(
            lambda: job.run(get_current_worker().cancelled_event),
            thread=True, exclusive=True, group="engine", exit_on_error=False, name="engine",
        )  # fmt: skip
        self.refresh_bindings()

    def stop_all(self) -> None:
        """``x``: stop the rig now and cancel the run (the session stays resumable)."""
        rig = getattr(self.devices, "rig", None)
        if rig is not None:  # not a daemon: the stop sequence completes even if the app exits
            threading.Thread(target=self._stop_rig, args=(rig,), name="rig stop").start()
        if self.pending_capture is not None:
            self.pending_capture.withdraw()
            self.pending_capture = None
        if self.worker is not None and self.running and not self._stopping:
            self._stopping = True
            self.worker.cancel()
            self.app.notify(
                "Stopping: the rig is halted and the run is cancelled. The session keeps every frame; "
                "press s to resume.",
                title="stop",
                severity="warning",
            )
        elif rig is not None:
            self.app.notify("Rig stopped.", title="stop", severity="warning")
        if self.dialog is not None:
            dialog, self.dialog = self.dialog, None
            dialog.dismiss(None)

    def _stop_rig(self, rig: Any) -> None:
        try:
            rig.stop()
        except LabtoolError as exc:
            self.app.notify(f"could not stop the rig: {exc}", title="rig", severity="error", timeout=20)

    # -- messages from the worker -------------------------------------------------------------
    def on_devices_ready(self, message: DevicesReady) -> None:
        self.devices, self.camera, self.image_size = message.devices
        if self.camera is not None and self.app.config.live_preview != "off":
            self.run_worker(
                partial(
                    preview_loop,
                    self.camera,
                    enabled=self._preview_enabled,
                    stop=self._preview_stop,
                    post=lambda d: self.post_message(PreviewFrame(d)),
                    fail=lambda t: self.post_message(PreviewFailed(t)),
                    interval_s=self.app.config.preview_interval_s,
                ),
                thread=True,
                group="preview",
                exit_on_error=False,
                name="preview",
            )
        self._update_preview()
        self.refresh_bindings()

    def on_engine_progress(self, message: EngineProgress) -> None:
        e = message.event
        self.query_one(StepProgress).update_progress(e.fraction, e.message, e.eta_s)

    def on_engine_event(self, message: EngineEvent) -> None:
        e = message.event
        self.events.append(e)
        handler = getattr(self, f"_on_{e.name}", None)
        if handler is None:
            return
        try:
            handler(e)
        except Exception as exc:  # the display must never take the running engine down with it
            self._display_error(e.name, exc)

    def _display_error(self, what: str, exc: Exception) -> None:
        self.app.log.error(f"run screen: showing {what} failed: {exc!r}")
        self.app.notify(
            f"could not show {what} ({type(exc).__name__}: {exc}); the run goes on and the session keeps "
            "every frame",
            title="display",
            severity="warning",
        )

    def _on_run_start(self, e: ev.RunStart) -> None:
        self.session_root = Path(e.session)
        self.sub_title = f"{e.recipe} · {self.session_root.name}"

    def _on_step_start(self, e: ev.StepStart) -> None:
        steps = self.query_one(StepList)
        if e.skipped:
            steps.set_state(e.step, "skipped")
            return
        steps.set_state(e.step, "running")
        self._step = self.recipe.step(e.step) if self.recipe else None
        self._step_state = "running"
        self.query_one(StepProgress).reset(e.title)
        ins = self.query_one(Instructions)
        ins.instruct(e.title)
        ins.hint(self._step_hint())
        self._update_preview()
        self.refresh_bindings()

    def _on_step_stop(self, e: ev.StepStop) -> None:
        self.query_one(StepList).set_state(e.step, e.status, e.reason)
        self._step_state = e.status
        if e.status == "done":
            self.query_one(StepProgress).update_progress(1.0, "done")
        self._update_preview()

    def _on_instruction(self, e: ev.Instruction) -> None:
        ins = self.query_one(Instructions)
        ins.instruct(e.text)
        ins.hint(self._step_hint())

    def _on_frame_captured(self, e: ev.FrameCaptured) -> None:
        if self.image_size is None:
            self.image_size = frame_size(Path(e.path))
        self._load_frame(Path(e.path), e.index)

    def _on_features_found(self, e: ev.FeaturesFound) -> None:
        pts = np.asarray(e.points, float)
        self._detections[e.index] = (True, pts)
        size = self.image_size or (1, 1)
        pose = self.query_one(CoverageMap).add_view(e.index, pts, size)
        self.query_one(ViewsTable).set_view(e.index, True, tilt_deg=pose.tilt_deg)
        self._merge_detection(e.index)

    def _on_view_rejected(self, e: ev.ViewRejected) -> None:
        self._detections[e.index] = (False, e.reason)
        self.query_one(CoverageMap).remove_view(e.index)
        self.query_one(ViewsTable).set_view(e.index, False, reason=e.reason)
        self._merge_detection(e.index)

    def _on_warning(self, e: ev.Warning) -> None:
        self.query_one(Instructions).warn(e.text)
        self.app.notify(e.text, title=f"warning ({e.step})", severity="warning", timeout=10)

    def _on_error(self, e: ev.Error) -> None:
        where = f"step {e.step} failed" if e.step else "the run could not start"
        self.app.notify(e.text, title=where, severity="error", timeout=30)

    def _on_result(self, e: ev.Result) -> None:
        self.calibration = e.data
        self.refresh_bindings()

    def _on_run_stop(self, e: ev.RunStop) -> None:
        self.finished = e.exit_status
        ins = self.query_one(Instructions)
        if e.exit_status == "success":
            ins.instruct("Done: every step finished.")
            ins.hint("r: results   Esc: back to the home screen")
        elif e.exit_status == "abort":
            ins.instruct(f"Stopped: {e.reason}")
            ins.hint("The session keeps every captured frame. s: resume   Esc: back")
        else:
            ins.instruct(f"Failed: {e.reason}")
            ins.hint("The session keeps every captured frame. Fix the cause, then s: resume   Esc: back")

    def on_run_finished(self, message: RunFinished) -> None:
        self.running = False
        self.worker = None
        self.devices = None
        self.camera = None
        self.pending_capture = None
        self._preview_enabled.clear()
        self._preview_stop.set()
        self.outcome = message.outcome
        if message.error:
            self.finished = self.finished or "fail"
            self.query_one(Instructions).instruct(f"Failed: {message.error}")
            self.app.notify(message.error, title="run failed", severity="error", timeout=30)
        elif message.outcome is not None and message.outcome.recording_error:
            self.app.notify(
                f"the recording was not written: {message.outcome.recording_error}", severity="warning"
            )
        self.refresh_bindings()
        if self._leave_when_done:
            self._leave_when_done = False
            self.app.pop_screen()
        elif self.finished == "success" and self.session_root is not None:
            self.app.open_results(self.session_root)

    # -- prompts ----------------------------------------------------------------------------
    def on_prompt_request(self, message: PromptRequest) -> None:
        pending = message.pending
        p = pending.prompt
        if p.kind == "action" and p.key.startswith("capture_"):
            self.pending_capture = pending
            self.autocapture.reset()
            self.query_one(Instructions).hint(self._step_hint())
            self._update_preview()
            self.refresh_bindings()
            return
        title = self._step.title if self._step is not None and self._step.title else p.step
        self.dialog = dialog_for_prompt(p, title)
        self.app.push_screen(self.dialog, partial(self._dialog_answered, pending))

    def _dialog_answered(self, pending: PendingAnswer, value: Any) -> None:
        self.dialog = None
        if value is None:
            pending.withdraw()
            if self.running and not self._stopping:
                self.stop_all()
            return
        pending.resolve(value, "operator")

    def on_data_table_row_selected(self, event: ViewsTable.RowSelected) -> None:
        """Enter on a view in the table shows its frame (and verdict) in the preview."""
        if event.data_table.id != "views" or self.session_root is None:
            return
        event.stop()
        index = int(str(event.row_key.value))
        from ...session import Session

        path = self.session_root / "frames" / Session.frame_name(self._capture_step_id(), index)
        if path.is_file():
            self._load_frame(path, index)

    def _capture_step_id(self) -> str:
        if self._step is not None and self._step.kind == "capture_views":
            return self._step.id
        steps = [s.id for s in (self.recipe.steps if self.recipe else []) if s.kind == "capture_views"]
        return steps[0] if steps else "capture"

    def action_capture(self) -> None:
        self._capture("operator")

    def _capture(self, source: str) -> None:
        pending, self.pending_capture = self.pending_capture, None
        if pending is not None and pending.resolve(True, source):
            self.autocapture.reset()
            self.query_one(Instructions).hint("capturing ...")
            self._update_preview()
            self.refresh_bindings()

    def action_toggle_auto(self) -> None:
        self.auto_capture = not self.auto_capture
        self.app.notify(f"auto-capture {'on' if self.auto_capture else 'off'}", timeout=3)
        self.query_one(Instructions).hint(self._step_hint())

    def action_toggle_preview(self) -> None:
        self.preview_on = not self.preview_on
        self._update_preview()
        self.app.notify(f"live preview {'on' if self.preview_on else 'off'}", timeout=3)

    # -- preview ----------------------------------------------------------------------------
    def _in_sweep(self) -> bool:
        s = self._step
        return (
            s is not None
            and s.kind == "capture_views"
            and s.mode == "rig_sweep"
            and self._step_state == "running"
        )

    def _manual_capture(self) -> bool:
        s = self._step
        return (
            s is not None
            and s.kind == "capture_views"
            and s.mode == "manual"
            and self._step_state == "running"
        )

    def _update_preview(self) -> None:
        """Grab live frames only while that is useful and the camera is free for it."""
        mode = self.app.config.live_preview
        on = self.running and self.camera is not None and self.preview_on
        if mode == "capture":
            on = on and self.pending_capture is not None
        elif mode == "on":
            on = on and not self._in_sweep()
        else:
            on = False
        if on:
            self._preview_enabled.set()
        else:
            self._preview_enabled.clear()

    def on_preview_frame(self, message: PreviewFrame) -> None:
        data = message.data
        if data.source == "live" and not self._preview_enabled.is_set():
            return  # a frame grabbed just before the preview was paused
        if self.image_size is None:
            self.image_size = data.image_size
        try:
            self.query_one(Preview).show(data)
            if data.index is not None:
                self._merge_detection(data.index)
        except Exception as exc:  # see on_engine_event
            self._display_error("a preview frame", exc)
            return
        if data.source == "live":
            step = self._step.id if self._step is not None else ""
            self.live_frames[step] = self.live_frames.get(step, 0) + 1
            self._auto_capture(data)

    def on_preview_failed(self, message: PreviewFailed) -> None:
        self.app.notify(message.text, title="camera", severity="warning", timeout=8)

    def _auto_capture(self, data: PreviewData) -> None:
        """Answer the capture prompt when the pattern is steady in a pose not captured yet."""
        if self.pending_capture is None:
            self.autocapture.reset()
            return
        size = self.image_size or data.image_size
        seen = self.query_one(CoverageMap).poses
        verdict = self.autocapture.judge(
            data.vertices if data.ok else None, seen, size, auto=self.auto_capture
        )
        if verdict.capture:
            self._capture("auto-capture")
        else:
            self.query_one(Instructions).hint(verdict.hint)

    @work(thread=True, exclusive=True, group="frameload", exit_on_error=False)
    def _load_frame(self, path: Path, index: int) -> None:
        """Read a stored frame (worker thread) and show it in the preview."""
        from ...imageio import read_image

        try:
            data = preview_data(read_image(path), source=f"view {index + 1}", detect=False, index=index)
        except LabtoolError as exc:
            self.post_message(PreviewFailed(f"cannot show {path.name}: {exc}"))
            return
        self.post_message(PreviewFrame(data))

    def _merge_detection(self, index: int) -> None:
        """Overlay the engine's detection of view ``index`` on its frame, if the preview shows it."""
        preview = self.query_one(Preview)
        data = preview.data
        if data is None or data.index != index or index not in self._detections:
            return
        ok, what = self._detections[index]
        if ok:
            data.ok, data.vertices, data.reason = True, np.asarray(what), ""
        else:
            data.ok, data.reason = False, str(what)
        preview.show(data)

    def _show_stored(self, session: Any) -> None:
        """Views already in the store (a resumed session) into the table and the coverage map."""
        coverage, table = self.query_one(CoverageMap), self.query_one(ViewsTable)
        views = stored_views(session)
        for v in views:
            self._detections[v.index] = (True, v.vertices) if v.ok else (False, v.reason)
            if v.ok:
                self.image_size = self.image_size or frame_size(v.path) or (1, 1)
                pose = coverage.add_view(v.index, v.vertices, self.image_size)
                table.set_view(v.index, True, tilt_deg=pose.tilt_deg)
            else:
                table.set_view(v.index, False, reason=v.reason)
        if views:
            self._load_frame(views[-1].path, views[-1].index)

    # -- jogging the rig (manual capture) ----------------------------------------------------
    def action_jog(self, role: str, sign: int) -> None:
        rig = getattr(self.devices, "rig", None)
        if rig is None:
            return
        axis = next((a.name for a in rig.axes if a.role == role), None)
        if axis is None:
            self.app.notify(f"the rig has no {role} axis", severity="warning", timeout=4)
            return
        self._jog(rig, axis, sign * JOG_STEP_DEG)

    @work(thread=True, exclusive=True, group="jog", exit_on_error=False)
    def _jog(self, rig: Any, axis: str, delta: float) -> None:
        try:
            if not rig.homed:
                rig.home()
            pos = rig.move_by({axis: delta})
        except LabtoolError as exc:
            self.post_message(JogDone(None, str(exc)))
            return
        self.post_message(JogDone(pos))

    def on_jog_done(self, message: JogDone) -> None:
        if message.error:
            self.app.notify(message.error, title="rig", severity="error", timeout=10)
        else:
            where = ", ".join(f"{k} {v:g}" for k, v in (message.position or {}).items())
            self.query_one(Instructions).hint(f"rig at {where}. " + self._step_hint())

    # -- other actions ------------------------------------------------------------------------
    def action_results(self) -> None:
        if self.session_root is not None:
            self.app.open_results(self.session_root)

    def action_leave(self) -> None:
        if not self.running:
            self.app.pop_screen()
            return

        def answered(ok: bool | None) -> None:
            if ok:  # leave once the run has wound down (devices closed, frames kept)
                self._leave_when_done = True
                self.stop_all()

        self.app.push_screen(
            ConfirmDialog("A run is in progress. Stop it and leave?", title="leave the run",
                          default=False, escape_label="stay"),
            answered,
        )  # fmt: skip

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """Show only the keys that do something now."""
        if action == "start":
            return self.recipe is not None and not self.running and self.finished != "success"
        if action == "capture":
            return True if self.pending_capture is not None else (None if self._manual_capture() else False)
        if action == "toggle_auto":
            return self._manual_capture()
        if action == "jog":
            rig = getattr(self.devices, "rig", None)
            return bool(rig is not None and self._manual_capture())
        if action == "results":
            return (
                self.calibration is not None or self.finished == "success"
            ) and self.session_root is not None
        return True

    def _step_hint(self) -> str:
        s = self._step
        if s is None or s.kind != "capture_views":
            return "x: stop   ?: help on this step"
        if s.mode == "rig_sweep":
            return "The rig sweeps the pattern through its poses. x: stop the rig now"
        auto = "on" if self.auto_capture else "off"
        jog = "; arrows jog the rig" if getattr(self.devices, "rig", None) is not None else ""
        return f"c: capture now   a: auto-capture ({auto}) when steady in a new pose{jog}   x: stop"

    def help_content(self) -> tuple[str, str]:
        """Title and text of ``?``: the current step's help from the recipe."""
        s = self._step
        if s is None and self.recipe is not None:
            s = next(
                (st for st in self.recipe.steps if self.query_one(StepList).state_of(st.id) != "done"), None
            )
        if s is None:
            return "Run", "Run the recipe's steps in order. s: start or resume."
        text = s.help or f"No help for this step in the recipe ({s.kind})."
        return f"Step {s.id}: {s.title or s.kind}", f"{text}\n\nSteps: {LEGEND}"

    def palette_commands(self) -> list[tuple[str, str, Any]]:
        return [
            ("Start or resume the run", "Run the recipe (s)", self.action_start),
            ("Capture a view", "Capture now in a manual capture step (c)", self.action_capture),
            (
                "Toggle auto-capture",
                "Capture when the pattern is steady in a new pose (a)",
                self.action_toggle_auto,
            ),
            (
                "Toggle the live preview",
                "Grab live frames while the camera is free (v)",
                self.action_toggle_preview,
            ),
            ("Open the results", "K, distortion, residuals (r)", self.action_results),
        ]
