"""``labtool tui``: the operator's terminal UI (also what ``labtool`` with no arguments starts).

Textual and the devices are imported inside the command, so ``labtool --help`` stays instant.
"""

from __future__ import annotations

from pathlib import Path

import typer

from ._common import reports_errors

DEFAULT_SESSION_DIR = Path("sessions")


def tui(
    devices: str = typer.Option(
        "sim", "--devices", help="Device profile name or TOML file (default: the simulated lab)."
    ),
    recipe: Path | None = typer.Option(
        None,
        "--recipe",
        help="Open the run screen for this recipe (a name or a TOML file) instead of the home screen.",
    ),
    session_dir: Path = typer.Option(
        DEFAULT_SESSION_DIR, "--session-dir", help="Parent folder of session folders."
    ),
    resume: Path | None = typer.Option(None, "--resume", help="Open this interrupted session to resume it."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated devices (stored in the session)."),
) -> None:
    """Run recipes step by step in the terminal: live preview, prompts, background solving, results.

    Works in 80x24 over SSH. Keys are shown in the footer; ? gives help on the current step and
    Ctrl+P the command palette. x stops the rig and the run at any time.
    """
    reports_errors(_tui)(devices, recipe, session_dir, resume, seed)


def _tui(devices: str, recipe: Path | None, session_dir: Path, resume: Path | None, seed: int) -> None:
    from devices.profiles import load_profile

    from ..recipe import load_recipe
    from ..recipe.catalog import resolve_recipe
    from ..tui import make_app

    load_profile(devices)  # a bad profile is a one-line error before the screen opens
    if recipe is not None:
        recipe = resolve_recipe(recipe)  # a name (`labtool recipes`) or a file
        load_recipe(recipe)
    make_app(devices, recipe, session_dir, resume=resume, seed=seed).run()


def register(app: typer.Typer) -> None:
    """Add the ``tui`` command to ``app``."""
    app.command("tui")(tui)
