"""``labtool recipes`` and recipes by name (``labtool run NAME``): shipped and user recipes."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from labtool.cli import app
from labtool.errors import RecipeError
from labtool.recipe.catalog import list_recipes, resolve_recipe, shipped_recipe_paths

ROOT = Path(__file__).resolve().parents[2]
USER_RECIPE = """
[recipe]
name = "my-dodecagon"
description = "My own dodecagon run."

[[steps]]
kind = "print_pattern"
id = "print"
"""


@pytest.fixture
def user_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty user recipe folder ($XDG_CONFIG_HOME/labtool/recipes), and a cwd without recipes."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.chdir(tmp_path)
    d = tmp_path / "config" / "labtool" / "recipes"
    d.mkdir(parents=True)
    return d


def test_the_shipped_recipes_are_the_recipes_folder() -> None:
    shipped = shipped_recipe_paths()
    assert sorted(p.name for p in shipped) == sorted(p.name for p in (ROOT / "recipes").glob("*.toml"))
    assert "dodecagon-intrinsics" in {p.stem for p in shipped}


def test_recipes_lists_each_with_its_description(user_dir: Path) -> None:
    r = CliRunner().invoke(app, ["recipes"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    for p in shipped_recipe_paths():
        desc = tomllib.loads(p.read_text())["recipe"]["description"]
        [line] = [ln for ln in lines if ln.split()[0] == p.stem]
        assert "shipped" in line and desc in line
    assert "no recipes of yours" in r.stdout


def test_user_recipes_are_listed_and_take_the_name(user_dir: Path) -> None:
    (user_dir / "my-dodecagon.toml").write_text(USER_RECIPE)
    (user_dir / "dodecagon-intrinsics.toml").write_text(USER_RECIPE)
    (user_dir / "broken.toml").write_text("[recipe\n")
    r = CliRunner().invoke(app, ["recipes", "--json"])
    assert r.exit_code == 0, r.output
    by = {(e["name"], e["source"]): e for e in json.loads(r.stdout)}
    assert by[("my-dodecagon", "user")]["description"] == "My own dodecagon run."
    assert by[("dodecagon-intrinsics", "shipped")]["shadowed"] is True
    assert "TOML syntax error" in by[("broken", "user")]["error"]
    assert resolve_recipe("dodecagon-intrinsics") == user_dir / "dodecagon-intrinsics.toml"
    assert resolve_recipe("my-dodecagon") == user_dir / "my-dodecagon.toml"
    shipped = [e for e in list_recipes() if e.source == "shipped" and e.name == "dodecagon-intrinsics"]
    assert resolve_recipe(shipped[0].path) == shipped[0].path  # a file is taken as it is


def test_a_name_resolves_from_any_folder(user_dir: Path) -> None:
    path = resolve_recipe("distortion-lines")
    assert path.is_file() and path.name == "distortion-lines.toml"
    assert path in shipped_recipe_paths()


@pytest.mark.parametrize(
    ("arg", "expected"), [("nope", "no recipe of that name"), ("nope.toml", "no such recipe file")]
)
def test_an_unknown_recipe_is_one_line_listing_the_names(
    user_dir: Path, tmp_path: Path, arg, expected
) -> None:
    with pytest.raises(RecipeError, match=expected):
        resolve_recipe(arg)
    r = CliRunner().invoke(app, ["run", arg, "--headless", "--session-dir", str(tmp_path / "s")])
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labtool: error:") and expected in lines[0]
    assert "dodecagon-intrinsics" in lines[0] and "labtool recipes" in lines[0]
    assert not (tmp_path / "s").exists()  # refused before a session folder is made
