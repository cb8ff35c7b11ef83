"""The home screen: the recipes found (shipped and the user's folder), the device profile in use
with each device's status, and the recent sessions with their outcome."""

from __future__ import annotations

from typing import Any, ClassVar

from textual import on, work
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.screen import Screen
from textual.widgets import DataTable, Footer, Header, OptionList, Static
from textual.widgets.option_list import Option

from ...errors import LabtoolError
from ..data import DeviceStatus, SessionEntry, check_device, find_recipes, profile_devices, recent_sessions
from .prompts import ChoiceDialog

STATUS_STYLE = {
    "simulated": "cyan",
    "connected": "green",
    "file": "green",
    "error": "bold red",
    "not checked": "dim",
    "checking": "yellow",
}
OUTCOME_STYLE = {"done": "green", "failed": "bold red", "cancelled": "magenta", "running": "yellow"}


class HomeScreen(Screen[None]):
    """Pick a recipe to run, a session to resume or review, and the device profile."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("x", "app.stop", "STOP"),
        Binding("enter", "open", "Open", priority=True),
        Binding("r", "resume", "Resume"),
        Binding("v", "view", "Results"),
        Binding("d", "devices", "Devices"),
        Binding("f5", "reload", "Reload", show=False),
        Binding("q", "app.quit", "Quit"),
    ]

    def __init__(self) -> None:
        super().__init__()
        self.recipes: list[Any] = []
        self.sessions: list[SessionEntry] = []
        self.device_rows: list[DeviceStatus] = []

    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal(id="home-top"):
            yield OptionList(id="recipes")
            yield Static("", id="devices")
        yield DataTable(id="sessions", cursor_type="row")
        yield Static("", id="home-hint")
        yield Footer()

    def on_mount(self) -> None:
        self.title = "labtool"
        self.sub_title = "home"
        self.query_one("#sessions", DataTable).add_columns("session", "created", "outcome", "RMS px")
        self.reload()
        self.query_one("#recipes", OptionList).focus()

    def on_screen_resume(self) -> None:
        self.reload_sessions()

    def action_reload(self) -> None:
        self.reload()

    def reload(self) -> None:
        self.reload_recipes()
        self.reload_devices()
        self.reload_sessions()

    # -- recipes ----------------------------------------------------------------------------
    def reload_recipes(self) -> None:
        from rich.text import Text

        options = self.query_one("#recipes", OptionList)
        highlighted = options.highlighted
        options.clear_options()
        self.recipes = find_recipes(self.app.config.user_recipe_dir)
        for i, r in enumerate(self.recipes):
            prompt = Text(r.name, style="bold")
            prompt.append(f"  {r.source}", style="dim")
            if r.error:
                prompt.append(f"\n  invalid: {r.error}", style="red")
            else:
                prompt.append(f"\n  {r.title} ({r.steps} steps)", style="")
            options.add_option(Option(prompt, id=str(i)))
        if self.recipes:
            options.highlighted = min(highlighted or 0, len(self.recipes) - 1)
        options.border_title = "recipes"
        options.border_subtitle = f"+ {self.app.user_recipe_dir_label}"

    # -- devices ----------------------------------------------------------------------------
    def reload_devices(self) -> None:
        panel = self.query_one("#devices", Static)
        try:
            profile = self.app.load_profile()
        except LabtoolError as exc:
            self.device_rows = [DeviceStatus("profile", "", "error", str(exc))]
            self._show_devices()
            panel.border_title = f"devices: {self.app.profile_label}"
            self.app.notify(str(exc), title="device profile", severity="error", timeout=15)
            return
        self.device_rows = profile_devices(profile)
        self._show_devices()
        panel.border_title = f"devices: profile {profile.name}"
        panel.border_subtitle = profile.description[:60] if profile.description else ""
        for d in self.device_rows:
            if d.status == "not checked":
                self._set_device(DeviceStatus(d.role, d.backend, "checking", d.detail))
                self._check(profile, d.role)

    def _show_devices(self) -> None:
        from rich.text import Text

        t = Text()
        for i, d in enumerate(self.device_rows):
            if i:
                t.append("\n")
            t.append(f"{d.role:<10}", style="bold")
            t.append(f"{d.backend:<8}")
            t.append_text(_styled(d.status))
            if d.detail:
                t.append(f"\n  {d.detail}", style="dim")
        if not self.device_rows:
            t.append("the profile configures no devices", style="dim")
        self.query_one("#devices", Static).update(t)

    def _set_device(self, status: DeviceStatus) -> None:
        self.device_rows = [status if d.role == status.role else d for d in self.device_rows]
        self._show_devices()

    @work(thread=True, group="devcheck", exit_on_error=False)
    def _check(self, profile: Any, role: str) -> None:
        status = check_device(profile, role)
        self.app.call_from_thread(self._set_device, status)

    def action_devices(self) -> None:
        from devices.profiles import list_profiles

        choices = [(str(p.path), f"{p.name}  ({p.source})") for p in list_profiles()]
        self.app.push_screen(
            ChoiceDialog("Device profile for the next run:", choices, title="devices"), self._profile_chosen
        )

    def _profile_chosen(self, path: str | None) -> None:
        if path:
            self.app.set_profile(path)
            self.reload_devices()

    # -- sessions ---------------------------------------------------------------------------
    def reload_sessions(self) -> None:
        table = self.query_one("#sessions", DataTable)
        table.clear()
        self.sessions = recent_sessions(self.app.config.session_dir)
        for s in self.sessions:
            rms = "" if s.rms_px is None else f"{s.rms_px:.4f}"
            table.add_row(s.root.name, s.when, _styled(s.status, OUTCOME_STYLE), rms)
        table.border_title = f"recent sessions in {self.app.config.session_dir}"
        hint = (
            "Enter: run the recipe / open the session   r: resume   v: results   d: device profile   ?: help"
        )
        self.query_one("#home-hint", Static).update(hint)

    def _selected_session(self) -> SessionEntry | None:
        table = self.query_one("#sessions", DataTable)
        if not self.sessions or table.cursor_row is None or not 0 <= table.cursor_row < len(self.sessions):
            return None
        return self.sessions[table.cursor_row]

    # -- actions ----------------------------------------------------------------------------
    @on(OptionList.OptionSelected, "#recipes")
    def _recipe_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self._run_recipe(event.option_index)

    @on(DataTable.RowSelected, "#sessions")
    def _session_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        self._open_session(self._selected_session())

    def action_open(self) -> None:
        focused = self.focused
        if focused is not None and focused.id == "sessions":
            self._open_session(self._selected_session())
        else:
            self._run_recipe(self.query_one("#recipes", OptionList).highlighted)

    def _run_recipe(self, row: int | None) -> None:
        if row is None or not 0 <= row < len(self.recipes):
            return
        entry = self.recipes[row]
        if entry.error:
            self.app.notify(entry.error, title="invalid recipe", severity="error", timeout=15)
            return
        self.app.open_run(entry.path)

    def _open_session(self, s: SessionEntry | None) -> None:
        if s is None:
            return
        if s.status == "done":
            self.app.open_results(s.root)
        else:
            self.app.open_run(None, resume=s.root)

    def action_resume(self) -> None:
        s = self._selected_session()
        if s is None:
            self.app.notify("select a session in the list first", timeout=4)
        elif not s.resumable:
            self.app.notify(f"{s.root.name} is complete: v shows its results", timeout=5)
        else:
            self.app.open_run(None, resume=s.root)

    def action_view(self) -> None:
        s = self._selected_session()
        if s is not None:
            self.app.open_results(s.root)

    def help_content(self) -> tuple[str, str]:
        return (
            "labtool",
            "Pick a recipe and press Enter to run it step by step on the device profile shown; "
            "a session that failed or was stopped can be resumed (r); a finished one shows its "
            "results (v). Recipes come from labtool's recipes/ folder and your user folder.",
        )

    def palette_commands(self) -> list[tuple[str, str, Any]]:
        return [
            ("Run the selected recipe", "Open the run screen (Enter)", self.action_open),
            ("Resume the selected session", "Continue a failed or stopped session (r)", self.action_resume),
            ("Show the selected session's results", "(v)", self.action_view),
            ("Choose the device profile", "(d)", self.action_devices),
            ("Reload the lists", "Recipes, devices, sessions (F5)", self.action_reload),
        ]


def _styled(status: str, styles: dict[str, str] = STATUS_STYLE) -> Any:
    from rich.text import Text

    return Text(status, style=styles.get(status, ""))
