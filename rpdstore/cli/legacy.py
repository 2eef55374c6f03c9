"""``rpdstore legacy``: look inside legacy files without a store."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli._errors import cli_errors
from rpdstore.importers.csimpledb.files import read_legacy

app = typer.Typer(no_args_is_help=True, help="Inspect legacy CSimpleDatabase files.")


@app.command()
def dump(
    file: Annotated[Path, typer.Argument(help="A legacy file (XML, binary or gzip).")],
) -> None:
    """Print what MRPT would read from FILE, as JSON in the test vectors' shape.

    Tables come in MRPT's order; bytes that are not UTF-8 appear as \\udcXX escapes.

    Example: rpdstore legacy dump roboticPlatformDescriptors.db
    """
    with cli_errors():
        sys.stdout.write(read_legacy(file).document.to_json())


@app.command()
def sample() -> None:
    """Print the path of the bundled sample RPD database (4 robots, Picasso selected).

    Example: rpdstore import "$(rpdstore legacy sample)"
    """
    from rpdstore.data import sample_path

    typer.echo(str(sample_path()))
