"""placeholder"""

import typer

calibrate_app = typer.Typer()
