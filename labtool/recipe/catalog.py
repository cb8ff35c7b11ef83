"""The recipes a user can run by name: those shipped with labtool and those in the user's folder.

Shipped recipes are package data (the ``recipes`` package's ``*.toml``, read through
:mod:`importlib.resources`, so they are found from an installed wheel as from the checkout);
user recipes are the ``*.toml`` in ``$XDG_CONFIG_HOME/labtool/recipes`` (default ``~/.config``).
A recipe's name is its file name without ``.toml``; a user recipe of the same name as a shipped
one takes its place (the shipped one stays reachable by path).

    >>> resolve_recipe("dodecagon-intrinsics").name  # doctest: +SKIP
    'dodecagon-intrinsics.toml'
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

from ..errors import LabtoolError, RecipeError
from .schema import load_recipe

SHIPPED_PACKAGE = "recipes"
"""The package whose ``*.toml`` data files are the shipped recipes."""


def user_recipe_dir() -> Path:
    """The user's recipe folder: ``$XDG_CONFIG_HOME/labtool/recipes`` (default ``~/.config``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "labtool" / "recipes"


def shipped_recipe_paths() -> list[Path]:
    """The shipped recipe files, sorted by name."""
    root = resources.files(SHIPPED_PACKAGE)
    return sorted(Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml") and p.is_file())


@dataclass(frozen=True)
class RecipeEntry:
    """A recipe found by name: ``source`` is ``shipped`` or ``user``; ``title`` and
    ``description`` come from its ``[recipe]`` table; ``error`` is the one-line validation error
    of a recipe that does not load (it is listed, not run); ``shadowed``: a shipped recipe hidden
    by a user recipe of the same name."""

    name: str
    path: Path
    source: str
    title: str = ""
    description: str = ""
    n_steps: int = 0
    error: str = ""
    shadowed: bool = False


def _entry(path: Path, source: str) -> RecipeEntry:
    try:
        rec, _ = load_recipe(path)
    except LabtoolError as exc:
        return RecipeEntry(path.stem, path, source, "(invalid recipe)", error=str(exc))
    info = rec.recipe
    return RecipeEntry(path.stem, path, source, info.title, info.description, len(rec.steps))


def list_recipes(user_dir: Path | None = None) -> list[RecipeEntry]:
    """The shipped recipes, then the user's (``user_dir``, default :func:`user_recipe_dir`)."""
    udir = user_recipe_dir() if user_dir is None else Path(user_dir)
    user = sorted(udir.glob("*.toml")) if udir.is_dir() else []
    names = {p.stem for p in user}
    out = [_entry(p, "shipped") for p in shipped_recipe_paths()]
    out = [replace(e, shadowed=e.name in names) for e in out]
    return out + [_entry(p, "user") for p in user]


def resolve_recipe(name_or_path: str | Path, user_dir: Path | None = None) -> Path:
    """The recipe file meant by ``name_or_path``: an existing file, else a user recipe of that
    name, else a shipped one. Raises :class:`RecipeError` listing the names there are."""
    given = Path(name_or_path)
    if given.is_file():
        return given
    text = str(name_or_path)
    looks_like_path = given.suffix == ".toml" or os.sep in text or (os.altsep or os.sep) in text
    if not looks_like_path:
        udir = user_recipe_dir() if user_dir is None else Path(user_dir)
        for path in [udir / f"{text}.toml", *[p for p in shipped_recipe_paths() if p.stem == text]]:
            if path.is_file():
                return path
    known = sorted({e.name for e in list_recipes(user_dir)})
    what = "no such recipe file" if looks_like_path else "no recipe of that name"
    raise RecipeError(
        f"{text}: {what}",
        advice=f"give a recipe file or one of: {', '.join(known)} (`labtool recipes` lists them)",
    )
