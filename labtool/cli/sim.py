"""placeholder"""

import typer

sim_app = typer.Typer()
