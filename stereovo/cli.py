"""The ``stereovo`` command line (typer)."""

from __future__ import annotations

import typer

app = typer.Typer(help="Stereo visual odometry with a non-holonomic constraint, and its testbench.", no_args_is_help=True)


@app.command()
def version() -> None:
    """Print the version."""
    from stereovo import __version__

    typer.echo(__version__)


if __name__ == "__main__":
    app()
