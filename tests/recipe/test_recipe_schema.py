"""Recipes are validated data: malformed ones give one clear line, never a traceback."""

from __future__ import annotations

import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from labtool.cli import app
from labtool.errors import RecipeError
from labtool.recipe import load_recipe, parse_recipe
from recipes import shipped_recipes

GOOD = """
[recipe]
name = "t"

[[steps]]
kind = "print_pattern"
id = "print"

[[steps]]
kind = "capture_views"
id = "capture"
count = 8

[[steps]]
kind = "solve"
id = "solve"
"""


def test_shipped_recipes_validate():
    paths = shipped_recipes()
    assert any(p.name == "dodecagon-intrinsics.toml" for p in paths)
    for p in paths:
        recipe, _ = load_recipe(p)
        assert recipe.steps


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            GOOD.replace('kind = "solve"', 'kind = "dance"'),
            ["r.toml:15:", "steps[2](solve)", "unknown step kind 'dance'"],
        ),
        (
            GOOD.replace("count = 8", 'count = "many"'),
            ["r.toml:12:", "steps[1](capture).count", "valid integer"],
        ),
        (GOOD.replace('id = "solve"', ""), ["r.toml:14:", "steps[2].id", "missing required key"]),
        (GOOD.replace('name = "t"', ""), ["r.toml", "recipe.name", "missing required key"]),
        (
            GOOD.replace("count = 8", "count = 8\nspeed = 3"),
            ["r.toml:13:", "steps[1](capture).speed", "unknown key"],
        ),
        (GOOD.replace("[[steps]]", "[[steps]", 1), ["r.toml", "TOML syntax error"]),
        (GOOD + '\n[[steps]]\nkind = "save"\nid = "solve"\n', ["r.toml", "two steps have the id 'solve'"]),
        (GOOD.replace("count = 8", "count = 0"), ["steps[1](capture).count", "greater than or equal to 1"]),
    ],
)
def test_malformed_recipes_name_file_line_and_key(text, expected):
    with pytest.raises(RecipeError) as err:
        parse_recipe(text, "r.toml")
    msg = str(err.value)
    assert "\n" not in msg
    for part in expected:
        assert part in msg


def test_cli_reports_malformed_recipe(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace('kind = "solve"', 'kind = "dance"'))
    r = CliRunner().invoke(app, ["run", str(p), "--headless", "--session-dir", str(tmp_path / "s")])
    assert r.exit_code == 2
    assert r.stderr.count("\n") == 1
    assert "bad.toml:15" in r.stderr and "dance" in r.stderr
    assert not (tmp_path / "s").exists()  # nothing was started


def test_missing_recipe_file(tmp_path):
    r = CliRunner().invoke(app, ["run", str(tmp_path / "none.toml"), "--headless"])
    assert r.exit_code == 2
    assert "no such recipe file" in r.stderr


toml_scalars = st.one_of(
    st.integers(-5, 500),
    st.floats(-10, 10, allow_nan=False),
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(["dodecagon", "rig_sweep", "manual", "a4"]),
)
step_dicts = st.dictionaries(
    st.sampled_from(
        ["kind", "id", "count", "mode", "pattern", "circumradius_mm", "views_from", "formats", "x"]
    ),
    st.one_of(toml_scalars, st.sampled_from(["print_pattern", "capture_views", "solve", "save", "dance"])),
    max_size=6,
)


def _to_toml(doc: dict) -> str:
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
        return repr(v)

    out = ["[recipe]"] + [f"{k} = {val(v)}" for k, v in doc["recipe"].items()]
    for step in doc["steps"]:
        out.append("[[steps]]")
        out += [f"{k} = {val(v)}" for k, v in step.items()]
    return "\n".join(out) + "\n"


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.one_of(st.just("ok-name"), st.text(max_size=6)),
    steps=st.lists(step_dicts, max_size=4),
    garbage=st.one_of(st.just(""), st.text(max_size=10)),
)
def test_random_recipes_never_traceback(name, steps, garbage):
    text = _to_toml({"recipe": {"name": name}, "steps": steps}) + garbage
    try:
        parse_recipe(text, "fuzz.toml")
    except RecipeError as err:
        assert "\n" not in str(err)
        assert str(err).startswith("fuzz.toml")


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_never_tracebacks(text):
    try:
        parse_recipe(text, "any.toml")
    except RecipeError as err:
        assert str(err).startswith("any.toml")


@pytest.mark.parametrize(
    "snippet",
    ['kind = "python"\nid = "x"\ncode = "import os"', 'kind = "solve"\nid = "x"\nhook = "os.system"'],
)
def test_recipe_is_never_code(snippet):
    # no step kind or key can name Python: both are refused by the schema
    text = GOOD + "\n[[steps]]\n" + snippet + "\n"
    assert tomllib.loads(text)  # valid TOML, refused by the schema
    with pytest.raises(RecipeError, match="unknown"):
        parse_recipe(text, "r.toml")
