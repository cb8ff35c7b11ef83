"""What a running step sees: the session, the devices, the event sink, prompts, cancellation."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from ..errors import Cancelled, RecipeError
from ..session import Session
from . import events as ev


class Answerer(Protocol):
    """Answers prompts: returns ``(value, source)``; raises a LabtoolError if it cannot."""

    def answer(self, prompt: ev.Prompt) -> tuple[Any, str]: ...


class HeadlessAnswerer:
    """Answers from an answers table (``{step_id: {key: value}}``, e.g. a TOML file) or, failing
    that, the prompt's default; a prompt with neither is a clear :class:`RecipeError`."""

    def __init__(
        self, answers: dict[str, dict[str, Any]] | None = None, *, use_defaults: bool = True
    ) -> None:
        self.answers = answers or {}
        self.use_defaults = use_defaults

    def answer(self, prompt: ev.Prompt) -> tuple[Any, str]:
        table = self.answers.get(prompt.step, {})
        if prompt.key in table:
            return table[prompt.key], "answers-file"
        if self.use_defaults and prompt.default is not None:
            return prompt.default, "default"
        raise RecipeError(
            f"prompt {prompt.step}.{prompt.key} ({prompt.text!r}) has no answer in headless mode",
            advice=f"add it to the answers file: [{prompt.step}] {prompt.key} = ...",
        )


@dataclass
class RunContext:
    """Handed to every step runner."""

    session: Session
    devices: Any  # devices.factory.DeviceSet or None (the engine does not import devices)
    run_uid: str
    emit: Callable[[ev.Event], None]
    answerer: Answerer
    cancel: threading.Event = field(default_factory=threading.Event)
    step_id: str = ""
    recipe: Any = None  # the Recipe being run (steps may look at earlier steps' parameters)
    _t0: float = field(default=0.0, repr=False)

    def check_cancel(self) -> None:
        """Raise :class:`Cancelled` if the run was cancelled."""
        if self.cancel.is_set():
            raise Cancelled(f"step {self.step_id} cancelled")

    def instruct(self, text: str) -> None:
        self.emit(ev.Instruction(run_uid=self.run_uid, step=self.step_id, text=text))

    def warn(self, text: str) -> None:
        self.session.warn(f"{self.step_id}: {text}")
        self.emit(ev.Warning(run_uid=self.run_uid, step=self.step_id, text=text))

    def progress(self, fraction: float, message: str = "") -> None:
        """Emit progress with an ETA extrapolated from the step's elapsed time."""
        self.check_cancel()
        now = time.monotonic()
        if fraction <= 0 or not self._t0:
            self._t0 = now if not self._t0 else self._t0
        elapsed = now - self._t0
        eta = elapsed * (1 - fraction) / fraction if fraction > 0.02 else None
        self.emit(
            ev.Progress(
                run_uid=self.run_uid,
                step=self.step_id,
                fraction=float(min(1.0, fraction)),
                message=message,
                eta_s=eta,
            )
        )

    def ask(
        self,
        key: str,
        text: str,
        kind: str,
        default: Any = None,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
    ) -> Any:
        """Prompt the operator (through the answerer) and validate the answer."""
        self.check_cancel()
        p = ev.Prompt(
            run_uid=self.run_uid,
            step=self.step_id,
            key=key,
            text=text,
            kind=kind,
            default=default,
            minimum=minimum,
            maximum=maximum,
        )
        self.emit(p)
        value, source = self.answerer.answer(p)
        value = _coerce(p, value)
        self.emit(ev.Answer(run_uid=self.run_uid, step=self.step_id, key=key, value=value, source=source))
        self.check_cancel()
        return value


def _coerce(p: ev.Prompt, value: Any) -> Any:
    where = f"answer to {p.step}.{p.key}"
    try:
        if p.kind == "float":
            v = float(value)
        elif p.kind == "int":
            v = int(value)
        elif p.kind == "bool":
            if isinstance(value, str):
                if value.lower() not in ("y", "yes", "true", "1", "n", "no", "false", "0"):
                    raise ValueError(value)
                v = value.lower() in ("y", "yes", "true", "1")
            else:
                v = bool(value)
        elif p.kind == "action":
            return True
        else:
            v = str(value)
    except (TypeError, ValueError):
        raise RecipeError(f"{where}: expected a {p.kind}, got {value!r}") from None
    if p.kind == "float" and not math.isfinite(v):
        raise RecipeError(f"{where}: expected a finite number, got {value!r}")
    low = p.minimum is not None and v < p.minimum
    high = p.maximum is not None and v > p.maximum
    if p.kind in ("float", "int") and (low or high):
        raise RecipeError(f"{where}: {v} is outside [{p.minimum}, {p.maximum}]")
    return v
