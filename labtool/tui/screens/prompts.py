"""Dialogs that return the operator's answer: typed ``ModalScreen[T]`` (frogmouth's
``YesNoDialog(ModalScreen[bool])``). ``None`` always means "no answer: stop" (Escape).

:func:`dialog_for_prompt` picks the dialog for an engine :class:`~labtool.recipe.events.Prompt`.
"""

from __future__ import annotations

from typing import Any, ClassVar

from textual import on
from textual.app import ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.validation import Integer, Number
from textual.widgets import Button, Input, Label, OptionList, Static
from textual.widgets.option_list import Option

from ...recipe import events as ev

DIALOG_CSS = """
{name} {{
    align: center middle;
}}
{name} > Vertical {{
    width: 70;
    max-width: 100%;
    height: auto;
    max-height: 100%;
    border: thick $accent;
    background: $surface;
    padding: 0 1;
}}
{name} .dialog-title {{
    text-style: bold;
    width: 100%;
}}
{name} .dialog-error {{
    color: $error;
    height: auto;
}}
{name} .dialog-keys {{
    color: $text-muted;
}}
{name} Horizontal {{
    height: auto;
    align: center middle;
}}
{name} Button {{
    margin: 0 1;
}}
"""


def _fmt(v: float | None) -> str:
    return "" if v is None else f"{v:g}"


class NumberDialog(ModalScreen[float | None]):
    """A number in ``[minimum, maximum]`` (an integer if ``integer``); Enter accepts a valid value."""

    DEFAULT_CSS = DIALOG_CSS.format(name="NumberDialog")
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Stop the run")]

    def __init__(
        self,
        text: str,
        *,
        title: str = "",
        default: float | None = None,
        minimum: float | None = None,
        maximum: float | None = None,
        integer: bool = False,
    ) -> None:
        super().__init__()
        self.text, self.title_text = text, title
        self.default, self.minimum, self.maximum, self.integer = default, minimum, maximum, integer

    def compose(self) -> ComposeResult:
        rng = ""
        if self.minimum is not None or self.maximum is not None:
            rng = f" (from {_fmt(self.minimum) or '-inf'} to {_fmt(self.maximum) or 'inf'})"
        validator = (Integer if self.integer else Number)(minimum=self.minimum, maximum=self.maximum)
        with Vertical():
            if self.title_text:
                yield Label(self.title_text, classes="dialog-title")
            yield Static(self.text + rng)
            yield Input(
                value=_fmt(self.default),
                type="integer" if self.integer else "number",
                validators=[validator],
                id="answer",
            )
            yield Label("", classes="dialog-error", id="error")
            yield Label("Enter: OK   Esc: stop the run", classes="dialog-keys")

    @on(Input.Changed, "#answer")
    def _changed(self, event: Input.Changed) -> None:
        res = event.validation_result
        self.query_one("#error", Label).update(
            "" if res is None or res.is_valid else "; ".join(res.failure_descriptions)
        )

    @on(Input.Submitted, "#answer")
    def _submitted(self, event: Input.Submitted) -> None:
        res = event.validation_result
        if res is not None and not res.is_valid:
            self.query_one("#error", Label).update("; ".join(res.failure_descriptions))
            return
        try:
            value = int(event.value) if self.integer else float(event.value)
        except ValueError:
            self.query_one("#error", Label).update("enter a number")
            return
        self.dismiss(value)

    def action_cancel(self) -> None:
        self.dismiss(None)


class TextDialog(ModalScreen[str | None]):
    """A line of text (a path, a name); Enter accepts it unless it is empty."""

    DEFAULT_CSS = DIALOG_CSS.format(name="TextDialog")
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def __init__(
        self, text: str, *, title: str = "", default: str = "", cancel_label: str = "cancel"
    ) -> None:
        super().__init__()
        self.text, self.title_text, self.default, self.cancel_label = text, title, default, cancel_label

    def compose(self) -> ComposeResult:
        with Vertical():
            if self.title_text:
                yield Label(self.title_text, classes="dialog-title")
            yield Static(self.text)
            yield Input(value=self.default, id="answer")
            yield Label("", classes="dialog-error", id="error")
            yield Label(f"Enter: OK   Esc: {self.cancel_label}", classes="dialog-keys")

    @on(Input.Submitted, "#answer")
    def _submitted(self, event: Input.Submitted) -> None:
        if not event.value.strip():
            self.query_one("#error", Label).update("enter a value")
            return
        self.dismiss(event.value.strip())

    def action_cancel(self) -> None:
        self.dismiss(None)


class ConfirmDialog(ModalScreen[bool | None]):
    """Yes or no (``y``/``n``, or the buttons); with ``no_label=None`` a single "continue"."""

    DEFAULT_CSS = DIALOG_CSS.format(name="ConfirmDialog")
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "Yes", show=False),
        Binding("n", "answer(False)", "No", show=False),
        Binding("escape", "cancel", "Cancel"),
    ]

    def __init__(
        self,
        text: str,
        *,
        title: str = "",
        yes_label: str = "Yes",
        no_label: str | None = "No",
        default: bool = True,
        escape_label: str = "stop the run",
    ) -> None:
        super().__init__()
        self.text, self.title_text = text, title
        self.yes_label, self.no_label, self.default, self.escape_label = (
            yes_label,
            no_label,
            default,
            escape_label,
        )

    def compose(self) -> ComposeResult:
        with Vertical():
            if self.title_text:
                yield Label(self.title_text, classes="dialog-title")
            yield Static(self.text)
            with Horizontal():
                yield Button(self.yes_label, variant="primary", id="yes")
                if self.no_label is not None:
                    yield Button(self.no_label, id="no")
            keys = "y/n or the buttons" if self.no_label is not None else "Enter"
            yield Label(f"{keys}   Esc: {self.escape_label}", classes="dialog-keys")

    def on_mount(self) -> None:
        target = "#yes" if self.default or self.no_label is None else "#no"
        self.query_one(target, Button).focus()

    @on(Button.Pressed)
    def _pressed(self, event: Button.Pressed) -> None:
        self.dismiss(event.button.id == "yes")

    def action_answer(self, value: bool) -> None:
        if self.no_label is None and not value:
            return
        self.dismiss(value)

    def action_cancel(self) -> None:
        self.dismiss(None)


def dialog_for_prompt(prompt: ev.Prompt, step_title: str = "") -> ModalScreen[Any]:
    """The dialog that answers ``prompt`` (by its ``kind``)."""
    title = step_title or prompt.step
    if prompt.kind in ("float", "int"):
        return NumberDialog(
            prompt.text,
            title=title,
            default=prompt.default,
            minimum=prompt.minimum,
            maximum=prompt.maximum,
            integer=prompt.kind == "int",
        )
    if prompt.kind == "bool":
        return ConfirmDialog(prompt.text, title=title, default=bool(prompt.default is None or prompt.default))
    if prompt.kind == "action":
        return ConfirmDialog(prompt.text, title=title, yes_label="Continue", no_label=None)
    return TextDialog(
        prompt.text, title=title, default="" if prompt.default is None else str(prompt.default),
        cancel_label="stop the run",
    )  # fmt: skip


class ChoiceDialog(ModalScreen[str | None]):
    """One of ``choices`` (``(value, label)`` pairs), picked with the cursor and Enter."""

    DEFAULT_CSS = (
        DIALOG_CSS.format(name="ChoiceDialog")
        + """
    ChoiceDialog OptionList {
        height: auto;
        max-height: 12;
    }
    """
    )
    BINDINGS: ClassVar[list[BindingType]] = [Binding("escape", "cancel", "Cancel")]

    def __init__(
        self, text: str, choices: list[tuple[str, str]], *, title: str = "", current: str = ""
    ) -> None:
        super().__init__()
        self.text, self.choices, self.title_text, self.current = text, choices, title, current

    def compose(self) -> ComposeResult:
        with Vertical():
            if self.title_text:
                yield Label(self.title_text, classes="dialog-title")
            yield Static(self.text)
            yield OptionList(*[Option(label, id=value) for value, label in self.choices], id="choices")
            yield Label("Enter: choose   Esc: cancel", classes="dialog-keys")

    def on_mount(self) -> None:
        ol = self.query_one(OptionList)
        ids = [v for v, _ in self.choices]
        if self.current in ids:
            ol.highlighted = ids.index(self.current)
        ol.focus()

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(event.option.id)

    def action_cancel(self) -> None:
        self.dismiss(None)
