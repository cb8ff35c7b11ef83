"""The labtool Textual app and its one factory, :func:`make_app` (used by ``labtool tui`` and by
the tests). The app only holds the configuration and switches screens; the screens do the work.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from textual.app import App, SystemCommand
from textual.binding import Binding, BindingType
from textual.screen import Screen

from .data import user_recipe_dir
from .screens.help import HelpScreen
from .screens.home import HomeScreen
from .screens.results import ResultsScreen
from .screens.run import RunScreen


@dataclass
class TuiConfig:
    """What the app runs with.

    profile: device profile (a name, a ``.toml`` path or a ``devices.profiles.Profile``).
    recipe: open the run screen for this recipe at start (None: the home screen).
    resume: open the run screen on this interrupted session at start.
    session_dir: parent folder of session folders.
    seed: seed of the simulated devices (stored in the session).
    sim_scale: resolution factor of the sim camera (fast tests; stored in the session).
    user_recipe_dir: the user's recipe folder (None: ``$XDG_CONFIG_HOME/labtool/recipes``).
    live_preview: ``on`` (grab live frames whenever the camera is free), ``capture`` (only while
        a manual capture step waits for a view) or ``off``.
    preview_interval_s: minimum time between live preview frames.
    auto_capture: manual capture steps start with auto-capture on.
    autostart: a run screen starts its run at once (else on ``s``).
    record: regenerate ``recording.rrd`` at the end of a run.
    """

    profile: Any = "sim"
    recipe: Path | None = None
    resume: Path | None = None
    session_dir: Path = Path("sessions")
    seed: int = 0
    sim_scale: float = 1.0
    user_recipe_dir: Path | None = None
    live_preview: str = "on"
    preview_interval_s: float = 0.25
    auto_capture: bool = True
    autostart: bool = True
    record: bool = True


class LabtoolApp(App[None]):
    """labtool's operator interface."""

    CSS_PATH = "labtool.tcss"
    TITLE = "labtool"
    HORIZONTAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-narrow"), (120, "-wide")]
    VERTICAL_BREAKPOINTS: ClassVar[list[tuple[int, str]]] = [(0, "-short"), (36, "-tall")]
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("x", "stop", "STOP", show=False),
        Binding("question_mark", "help", "Help", key_display="?"),
    ]

    def __init__(self, config: TuiConfig) -> None:
        super().__init__()
        self.config = config
        self.run_screen: RunScreen | None = None
        self.notices: list[tuple[str, str, str]] = []
        """Every notification shown, as ``(severity, title, message)`` (the operator's log)."""

    # -- configuration ----------------------------------------------------------------------
    @property
    def profile_label(self) -> str:
        p = self.config.profile
        return str(getattr(p, "name", None) or Path(str(p)).stem or "sim")

    @property
    def user_recipe_dir_label(self) -> str:
        return str(self.config.user_recipe_dir or user_recipe_dir())

    def load_profile(self) -> Any:
        """The configured profile, validated (raises :class:`~labtool.errors.InputError`)."""
        from devices.profiles import Profile, load_profile

        p = self.config.profile
        return p if isinstance(p, Profile) else load_profile(p)

    def set_profile(self, profile: Any) -> None:
        self.config.profile = profile

    # -- screens ----------------------------------------------------------------------------
    def get_default_screen(self) -> Screen:
        return HomeScreen()

    def on_mount(self) -> None:
        if self.config.resume is not None:
            self.open_run(None, resume=self.config.resume)
        elif self.config.recipe is not None:
            self.open_run(self.config.recipe)

    def open_run(self, recipe: Path | None, *, resume: Path | None = None) -> None:
        """Push the run screen for ``recipe`` (or to resume a session)."""
        if self.run_screen is not None and self.run_screen.running and self.run_screen in self.screen_stack:
            self.notify("a run is in progress: stop it (x) or wait for it to end", severity="warning")
            return
        self.run_screen = RunScreen(recipe, resume=resume)
        self.push_screen(self.run_screen)

    def open_results(self, root: Path) -> None:
        self.push_screen(ResultsScreen(root))

    def notify(
        self,
        message: str,
        *,
        title: str = "",
        severity: Any = "information",
        timeout: float | None = None,
        markup: bool = False,
    ) -> None:
        """Show a notification (thread-safe) and keep it in :attr:`notices`. Markup is off by
        default: messages quote paths and device replies, which may contain brackets."""
        self.notices.append((str(severity), title, message))
        super().notify(message, title=title, severity=severity, timeout=timeout, markup=markup)

    # -- app-wide actions -------------------------------------------------------------------
    def action_stop(self) -> None:
        """Stop the rig now and cancel the run, from any screen."""
        if self.run_screen is not None and (self.run_screen.running or self.run_screen.devices is not None):
            self.run_screen.stop_all()
        else:
            self.notify("Nothing is running.", timeout=3)

    def action_help(self) -> None:
        if isinstance(self.screen, HelpScreen):
            return
        title, body = ("labtool", "")
        content = getattr(self.screen, "help_content", None)
        if callable(content):
            title, body = content()
        self.push_screen(HelpScreen(title, body, self.key_map()))

    def key_map(self) -> list[tuple[str, str]]:
        """``(key, description)`` of the screen's and the app's bindings that apply now."""
        rows: list[tuple[str, str]] = []
        seen: set[str] = set()
        for active in self.screen.active_bindings.values():
            b = active.binding
            if active.node not in (self, self.screen) or not b.description or not active.enabled:
                continue
            if b.description in seen:
                continue
            seen.add(b.description)
            rows.append((b.key_display or self.get_key_display(b), b.description))
        return rows

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        yield SystemCommand(
            "Stop the rig and the run", "Halt the rig now, cancel the run (x)", self.action_stop
        )
        yield SystemCommand("Help", "Help on the current step and the keys (?)", self.action_help)
        base = screen
        if isinstance(screen, HelpScreen) and len(self.screen_stack) > 1:
            base = self.screen_stack[-2]
        for title, help_text, callback in getattr(base, "palette_commands", lambda: [])():
            yield SystemCommand(title, help_text, callback)

    async def action_quit(self) -> None:
        """Quit; a run in progress is stopped first (its session stays resumable)."""
        if self.run_screen is not None and self.run_screen.running:
            self.run_screen.stop_all()
        self.exit()


def make_app(
    profile: Any = "sim",
    recipe: str | Path | None = None,
    session_dir: str | Path = "sessions",
    **options: Any,
) -> LabtoolApp:
    """The labtool app: ``profile`` (name, path or Profile), an optional ``recipe`` to open at
    start, the ``session_dir``; further :class:`TuiConfig` fields as keywords."""
    config = TuiConfig(
        profile=profile,
        recipe=Path(recipe) if recipe is not None else None,
        session_dir=Path(session_dir),
        **options,
    )
    return LabtoolApp(config)
