"""Recipes (TOML data), the engine that runs them, and the events it emits."""

from .context import HeadlessAnswerer, RunContext
from .engine import Engine
from .schema import Recipe, load_recipe, parse_recipe

__all__ = ["Engine", "HeadlessAnswerer", "Recipe", "RunContext", "load_recipe", "parse_recipe"]
