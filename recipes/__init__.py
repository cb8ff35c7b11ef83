"""The shipped recipes (TOML data files; this package only makes them installable)."""

from importlib import resources
from pathlib import Path


def shipped_recipes() -> list[Path]:
    """Paths of the recipe files installed with labtool."""
    return sorted(Path(str(p)) for p in resources.files(__name__).iterdir() if str(p).endswith(".toml"))
