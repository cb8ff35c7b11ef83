"""``labtool devices ...`` (placeholder until the devices layer lands)."""

from __future__ import annotations

import typer

devices_app = typer.Typer(help="Cameras, projectors and serial rigs: list, check, emulate.", no_args_is_help=True)
