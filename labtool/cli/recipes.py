"""``labtool recipes``: the recipes that ``labtool run NAME`` finds, with a line each."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ._common import reports_errors


@reports_errors
def recipes(
    as_json: Annotated[bool, typer.Option("--json", help="Print the list as JSON on stdout.")] = False,
    paths: Annotated[bool, typer.Option("--paths", help="Show each recipe's file.")] = False,
) -> None:
    """List the recipes: those shipped with labtool, then yours (~/.config/labtool/recipes).

    Run one by name, e.g. `labtool run dodecagon-intrinsics --headless`. A recipe of yours with
    the name of a shipped one takes its place.
    """
    from ..recipe.catalog import list_recipes, user_recipe_dir

    found = list_recipes()
    if as_json:
        out = [
            {
                "name": e.name,
                "source": e.source,
                "path": str(e.path),
                "title": e.title,
                "description": e.description,
                "steps": e.n_steps,
                "error": e.error,
                "shadowed": e.shadowed,
            }
            for e in found
        ]
        typer.echo(json.dumps(out, indent=2))
        return
    width = max((len(e.name) for e in found), default=4)
    for e in found:
        note = e.error or e.description or e.title
        if e.shadowed:
            note += " (hidden by your recipe of the same name)"
        typer.echo(f"{e.name:<{width}}  {e.source:<7}  {note}")
        if paths:
            typer.echo(f"{'':<{width}}  {'':<7}  {e.path}")
    udir = user_recipe_dir()
    where = str(udir).replace(str(Path.home()), "~", 1)
    if not any(e.source == "user" for e in found):
        typer.echo(f"(no recipes of yours in {where})")


def register(app: typer.Typer) -> None:
    """Add ``recipes`` to a typer app."""
    app.command("recipes")(recipes)
