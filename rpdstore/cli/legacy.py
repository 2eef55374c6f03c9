"""``rpdstore legacy``: look inside legacy files without a store."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import (
    MaxCellsOption,
    MaxRecordsOption,
    MaxSizeOption,
    MaxValueOption,
)

app = typer.Typer(no_args_is_help=True, help="Inspect legacy CSimpleDatabase files.")


@app.command()
def dump(
    file: Annotated[
        Path, typer.Argument(help="A legacy file (XML, binary or gzip).", readable=False)
    ],
    max_size: MaxSizeOption = None,
    max_records: MaxRecordsOption = None,
    max_cells: MaxCellsOption = None,
    max_value: MaxValueOption = None,
) -> None:
    """Print what MRPT would read from FILE, as JSON in the test vectors' shape.

    Tables come in MRPT's order; bytes that are not UTF-8 appear as \\udcXX escapes.

    Example: rpdstore legacy dump roboticPlatformDescriptors.db
    """
    with cli_errors():
        from rpdstore.importers.csimpledb.files import read_legacy

        sys.stdout.write(read_legacy(file).document.to_json())


@app.command()
def sample(
    devices: Annotated[
        bool,
        typer.Option(
            "--devices", help="The device sample instead: device tables, poses, joints, models."
        ),
    ] = False,
) -> None:
    """Print the path of a bundled sample RPD database.

    The default is MRPT's own output, 4 robots with Picasso selected; --devices gives
    4 robots (Guide, Porter, Scout, Scout2) with RPD_logical_devices tables and models.

    Example: rpdstore import "$(rpdstore legacy sample)"
    """
    from rpdstore.data import devices_sample_path, sample_path

    typer.echo(str(devices_sample_path() if devices else sample_path()))
