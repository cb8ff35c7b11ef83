"""Helpers shared by the CLI commands."""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import wraps
from typing import Any

import typer

from ..errors import LabtoolError


def fail(message: str, code: int) -> None:
    """Print ``labtool: error: message`` to stderr and exit with ``code``."""
    typer.echo(f"labtool: error: {message}", err=True)
    raise typer.Exit(code=code)


def reports_errors(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for a command: a :class:`LabtoolError` becomes one stderr line and its exit code.

    (Also works under typer's ``CliRunner``, which bypasses :func:`labtool.cli.main`.)
    """

    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except LabtoolError as err:
            typer.echo(f"labtool: error: {err}", err=True)
            raise typer.Exit(code=err.exit_code) from None
        except KeyboardInterrupt:
            typer.echo("labtool: interrupted", err=True)
            sys.exit(130)

    return wrapper
