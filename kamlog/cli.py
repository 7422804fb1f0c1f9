"""The ``kamlog`` command line: a thin typer layer over the library API.

Every command body parses options and calls one library function. ``KamlogError`` becomes one line on
stderr and exit code 2 (no traceback unless ``--debug``).
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from kamlog.errors import KamlogError

app = typer.Typer(
    name="kamlog",
    help="Record grasp-learning runs of kernel adaptive MCMC into MCAP, and analyse them offline.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_state = {"debug": False}


@app.callback()
def _main(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
) -> None:
    _state["debug"] = debug


def user_errors(func):
    """Turn KamlogError into one clear stderr line and a non-zero exit, unless --debug."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except KamlogError as exc:
            if _state["debug"]:
                raise
            typer.echo(f"kamlog: error: {exc}", err=True)
            raise typer.Exit(exc.exit_code) from None

    return wrapper


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
