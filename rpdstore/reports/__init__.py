"""Built-in reports: one ``.sql`` file each, run read-only on SQLite and PostgreSQL.

A report is plain SQL over the views and tables, with a header of ``--``
comment lines the runner reads:

``-- title: ...``
    one line for ``rpdstore report list``
``-- param: NAME [= DEFAULT]   help``
    a ``:NAME`` placeholder; without ``=`` it is required
``-- pivot: ROW COLUMN VALUE``
    the rows ``(…, COLUMN, VALUE)`` are turned into one row per ROW with one
    column per distinct COLUMN value (SQL has no portable dynamic pivot)
``-- chart: LABEL VALUE``
    ``--chart FILE`` draws the sum of VALUE per LABEL as a bar chart

Every other comment line of the header is the report's description.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from importlib.resources import files
from operator import itemgetter
from pathlib import Path
from typing import Any

from rpdstore.db.readonly import Limits, ResultTable, run_readonly
from rpdstore.errors import NotFoundError, UsageError
from rpdstore.suggest import did_you_mean


@dataclass(frozen=True, slots=True)
class Param:
    name: str
    default: str | None  # None: required
    help: str


@dataclass(frozen=True, slots=True)
class Report:
    name: str
    title: str
    description: str
    params: tuple[Param, ...]
    sql: str
    pivot: tuple[str, str, str] | None = None
    chart: tuple[str, str] | None = None

    def bind(self, given: Mapping[str, str]) -> dict[str, str]:
        """The placeholders' values: ``given`` over the defaults; unknown or missing → error."""
        known = {p.name: p for p in self.params}
        unknown = [k for k in given if k not in known]
        if unknown:
            raise UsageError(
                f"report {self.name!r} has no parameter {unknown[0]!r}; "
                + (f"its parameters: {', '.join(known)}" if known else "it takes none")
            )
        values = {p.name: p.default for p in self.params if p.default is not None}
        values.update(given)
        missing = [p.name for p in self.params if p.name not in values]
        if missing:
            raise UsageError(
                f"report {self.name!r} needs "
                + ", ".join(f"--param {m}=VALUE" for m in missing)
                + f" ({'; '.join(f'{p.name}: {p.help}' for p in self.params if p.name in missing)})"
            )
        return values


def _parse(name: str, text: str) -> Report:
    title, described, params = name, [], []
    pivot: tuple[str, str, str] | None = None
    chart: tuple[str, str] | None = None
    for line in text.splitlines():
        if not line.startswith("--"):
            break
        body = line[2:].strip()
        tag, _, rest = body.partition(":")
        if tag == "title":
            title = rest.strip()
        elif tag == "param":
            spec, _, help_text = rest.strip().partition("   ")
            pname, eq, default = spec.partition("=")
            params.append(Param(pname.strip(), default.strip() if eq else None, help_text.strip()))
        elif tag == "pivot":
            a, b, c = rest.split()
            pivot = (a, b, c)
        elif tag == "chart":
            a, b = rest.split()
            chart = (a, b)
        else:
            described.append(body)
    return Report(name, title, " ".join(described).strip(), tuple(params), text, pivot, chart)


def catalog() -> list[Report]:
    """Every built-in report, by name."""
    folder = files(__name__)
    found = [
        _parse(entry.name.removesuffix(".sql"), entry.read_text(encoding="utf-8"))
        for entry in folder.iterdir()
        if entry.name.endswith(".sql")
    ]
    return sorted(found, key=lambda r: r.name)


def get(name: str) -> Report:
    reports = {r.name: r for r in catalog()}
    if name not in reports:
        raise NotFoundError(
            f"no report {name!r}; the reports: {', '.join(reports)}{did_you_mean(name, reports)}"
        )
    return reports[name]


def pivoted(result: ResultTable, pivot: tuple[str, str, str]) -> ResultTable:
    """One row per distinct leading columns, one column per ``pivot[1]`` value (0 if absent).

    A row whose ``pivot[1]`` is NULL still makes its row (of zeros), no column.
    """
    _row, col, val = pivot
    ci, vi = result.columns.index(col), result.columns.index(val)
    keep = [i for i in range(len(result.columns)) if i not in (ci, vi)]
    kinds = sorted({r[ci] for r in result.rows if r[ci] is not None}, key=str)
    place = {k: i for i, k in enumerate(kinds)}
    row_key = itemgetter(*keep) if len(keep) > 1 else (lambda r: (r[keep[0]],))
    table: dict[tuple[Any, ...], list[Any]] = {}
    blank = [0] * len(kinds)
    for r in result.rows:
        key = row_key(r)
        cells = table.get(key)
        if cells is None:
            cells = table[key] = blank.copy()
        kind = r[ci]
        if kind is not None:  # a row with no column value (a robot with no devices)
            cells[place[kind]] = r[vi]
    columns = tuple(result.columns[i] for i in keep) + tuple(str(k) for k in kinds)
    return ResultTable(columns, [key + tuple(cells) for key, cells in table.items()])


def chart_counts(result: ResultTable, chart: tuple[str, str]) -> dict[str, int]:
    """The sum of ``chart[1]`` per ``chart[0]`` value, in first-seen order."""
    li, vi = result.columns.index(chart[0]), result.columns.index(chart[1])
    out: dict[str, int] = {}
    for r in result.rows:
        if r[li] is not None:
            out[str(r[li])] = out.get(str(r[li]), 0) + int(r[vi] or 0)
    return out


@dataclass(frozen=True, slots=True)
class Ran:
    report: Report
    raw: ResultTable  # as the SQL returned it
    table: ResultTable  # as shown (pivoted where the report says so)


def run(
    url: str, name: str, params: Mapping[str, str] | None = None, limits: Limits | None = None
) -> Ran:
    """Run report ``name`` on the store at ``url``, read-only, within ``limits``
    (time and result size, as ``rpdstore sql``: :class:`rpdstore.db.readonly.Limits`)."""
    report = get(name)
    raw = run_readonly(url, report.sql, report.bind(params or {}), limits)
    table = pivoted(raw, report.pivot) if report.pivot else raw
    return Ran(report, raw, table)


def draw_chart(ran: Ran, out: Path, store: str) -> str:
    """Draw the report's bar chart (its ``-- chart:`` columns) of ``ran`` to ``out``.

    The title names the report, the ``store`` and what is plotted
    (``device-inventory (fleet.sqlite): sum of count per type``); returns what
    was drawn, for the caller to say: ``bar chart of the sum of count per type, 5 bars``.
    """
    from rpdstore import plot  # matplotlib only when drawing

    if ran.report.chart is None:
        raise UsageError(f"report {ran.report.name!r} has no chart")
    label, value = ran.report.chart
    counts = chart_counts(ran.raw, ran.report.chart)
    what = f"sum of {value} per {label}"
    title = f"{ran.report.name} ({store}): {what}"
    plot.plot_counts(title, counts, out, xlabel=label, ylabel=value)
    n = len(counts)
    return f"bar chart of the {what}, {n} bar{'s' if n != 1 else ''}"
