"""Reports, read-only SQL and pictures on the command line."""

from __future__ import annotations

import csv
import sys
from decimal import Decimal
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from rpdstore.cli._context import store_of
from rpdstore.cli._errors import cli_errors
from rpdstore.cli._options import DbOption, check_picture
from rpdstore.cli._output import emit_json, emit_table
from rpdstore.errors import UsageError

if TYPE_CHECKING:
    from rpdstore.db.readonly import Limits, ResultTable

# The defaults of rpdstore.db.readonly.Limits (a test checks they agree): the
# CLI does not import the library before a command runs.
DEFAULT_TIMEOUT = 30.0
DEFAULT_MAX_ROWS = 100_000
DEFAULT_MAX_BYTES = 100_000_000


def _limits(timeout: float, max_rows: int, max_bytes: int) -> Limits:
    from rpdstore.db.readonly import Limits

    return Limits(timeout=timeout, max_rows=max_rows, max_bytes=max_bytes)


app = typer.Typer(no_args_is_help=True, help="Built-in SQL reports on the fleet.")

CsvFlag = Annotated[bool, typer.Option("--csv", help="Print CSV (with a header row).")]
JsonRowsFlag = Annotated[bool, typer.Option("--json", help="Print JSON: a list of objects.")]
TimeoutOption = Annotated[
    float,
    typer.Option(
        "--timeout",
        metavar="SECONDS",
        help="Stop the query after SECONDS (docs/reports.md: Your own SQL).",
        min=0.001,
    ),
]
MaxRowsOption = Annotated[
    int,
    typer.Option(
        "--max-rows",
        metavar="N",
        help="Refuse a result of more than N rows (held in memory).",
        min=1,
    ),
]
MaxBytesOption = Annotated[
    int,
    typer.Option(
        "--max-bytes",
        metavar="N",
        help="Refuse a result of more than N bytes of values (held in memory).",
        min=1,
    ),
]
ParamOption = Annotated[
    list[str] | None,
    typer.Option("--param", "-p", help="K=V: a value for the report's :K placeholder."),
]


def _params(given: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in given or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise UsageError(f"--param {item!r}: expected NAME=VALUE, e.g. --param key=baud_rate")
        out[key.strip()] = value
    return out


def _cell(v: Any) -> Any:
    """A value JSON can hold: PostgreSQL's numerics become int or float."""
    if v is None or isinstance(v, int | float | str):
        return v
    if isinstance(v, Decimal):
        return int(v) if v == v.to_integral_value() else float(v)
    return str(v)


def _one_format(as_csv: bool, as_json: bool) -> None:
    # Checked before anything runs or is drawn: a usage error must leave no chart behind.
    if as_csv and as_json:
        raise UsageError("choose one of --csv and --json")


def _emit(result: ResultTable, *, as_csv: bool, as_json: bool, title: str | None = None) -> None:
    _one_format(as_csv, as_json)
    if as_json:
        emit_json([dict(zip(result.columns, map(_cell, r), strict=True)) for r in result.rows])
    elif as_csv:
        out = csv.writer(sys.stdout, lineterminator="\n")
        out.writerow(result.columns)
        out.writerows(["" if v is None else v for v in r] for r in result.rows)
    else:
        rows = [["" if v is None else v for v in r] for r in result.rows]
        emit_table(list(result.columns), rows, title=title)


@app.command("list")
def list_(
    ctx: typer.Context,
    json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """List the built-in reports and their parameters.

    Example: rpdstore report list
    """
    from rpdstore import reports

    with cli_errors():
        found = reports.catalog()
        if json:
            emit_json(
                [
                    {
                        "name": r.name,
                        "title": r.title,
                        "description": r.description,
                        "params": [
                            {"name": p.name, "default": p.default, "help": p.help} for p in r.params
                        ],
                    }
                    for r in found
                ]
            )
            return
        emit_table(
            ["report", "what", "parameters"],
            [
                (
                    r.name,
                    r.title,
                    " ".join(p.name if p.default is None else f"[{p.name}]" for p in r.params),
                )
                for r in found
            ],
        )


@app.command()
def run(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help="A report from 'rpdstore report list'.")],
    param: ParamOption = None,
    as_csv: CsvFlag = False,
    as_json: JsonRowsFlag = False,
    chart: Annotated[
        Path | None,
        typer.Option(
            "--chart",
            help="Also draw the report's chart to this .png or .svg.",
            callback=check_picture,
        ),
    ] = None,
    quiet: Annotated[
        bool,
        typer.Option("--quiet", "-q", help="With --chart: no table, only the chart and its line."),
    ] = False,
    timeout: TimeoutOption = DEFAULT_TIMEOUT,
    max_rows: MaxRowsOption = DEFAULT_MAX_ROWS,
    max_bytes: MaxBytesOption = DEFAULT_MAX_BYTES,
    db: DbOption = None,
) -> None:
    """Run a built-in report, read-only; a table by default.

    With --chart FILE it also draws the report's bar chart, titled with the
    report, the store and the columns plotted, and says so on standard error
    ('wrote FILE (bar chart of ...)'), so that --csv or --json output stays
    clean; --quiet leaves out the table, so that line is all it prints.

    Example: rpdstore report run settings-key --param module=HAD_GPS --param key=baud_rate
    """
    with cli_errors(), store_of(ctx) as store:
        _one_format(as_csv, as_json)
        if quiet and chart is None:
            raise UsageError("--quiet goes with --chart: it leaves out the table")
        ran = store.report(name, _params(param), _limits(timeout, max_rows, max_bytes))
        drawn = None
        if chart is not None:
            from rpdstore import reports

            drawn = reports.draw_chart(ran, chart, store.display)
        if not quiet:
            _emit(ran.table, as_csv=as_csv, as_json=as_json, title=ran.report.title)
        if drawn is not None:
            typer.echo(f"wrote {chart} ({drawn})", err=True)


def sql(
    ctx: typer.Context,
    query: Annotated[str, typer.Argument(help="One SELECT (or WITH ... SELECT) statement.")],
    param: ParamOption = None,
    as_csv: CsvFlag = False,
    as_json: JsonRowsFlag = False,
    timeout: TimeoutOption = DEFAULT_TIMEOUT,
    max_rows: MaxRowsOption = DEFAULT_MAX_ROWS,
    max_bytes: MaxBytesOption = DEFAULT_MAX_BYTES,
    db: DbOption = None,
) -> None:
    """Run your own SQL on a read-only connection: any write is refused, nothing changes.

    The views v_params, v_settings, v_devices and v_device_inventory are the
    store's SQL face; the tables are readable too.  A query past --timeout is
    stopped, and a result past --max-rows or --max-bytes is refused: one line,
    exit 1.

    Example: rpdstore sql "SELECT robot, value FROM v_settings WHERE key = 'baud_rate'" --csv
    """
    with cli_errors(), store_of(ctx) as store:
        limits = _limits(timeout, max_rows, max_bytes)
        _emit(store.sql(query, _params(param), limits), as_csv=as_csv, as_json=as_json)


def plot(
    ctx: typer.Context,
    robot: Annotated[
        str | None, typer.Argument(help="A robot.", show_default="the selected one")
    ] = None,
    out: Annotated[
        Path,
        typer.Option(
            "--output", "-o", help="The picture to write: .png or .svg.", callback=check_picture
        ),
    ] = Path("robot.png"),
    joint: Annotated[
        list[str] | None,
        typer.Option("--joint", "-j", help="ID=VALUE: draw with this joint position."),
    ] = None,
    db: DbOption = None,
) -> None:
    """Draw a top view of ROBOT: its 2D shape and every device at its pose, with labels.

    Example: rpdstore plot Guide -o guide.svg --joint 3=45
    """
    from rpdstore.cli.devices import _joint

    with cli_errors(), store_of(ctx) as store:
        joints = dict(_joint(j) for j in joint or [])
        drawn = store.plot(out, robot, joints)
        if drawn.problem is not None:
            typer.echo(f"warning: {drawn.problem}; drawn without a footprint", err=True)
        n = drawn.devices
        typer.echo(f"{out}: {drawn.robot}, {n} device{'s' if n != 1 else ''}")
