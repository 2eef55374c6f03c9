"""Small helpers shared by the test modules (on sys.path through pytest's ``pythonpath``)."""

from __future__ import annotations

import html as html_text
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import sqlalchemy as sa
from typer.testing import Result

from rpdstore.db.engine import resolve_url
from rpdstore.importers.csimpledb.binary import write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.writer import write_xml

#: The installed ``rpdstore`` command of the interpreter running the tests (the
#: console script pip puts beside it): never a path of one machine.
RPDSTORE = Path(sys.executable).parent / "rpdstore"


def no_bug(result: Result) -> None:
    """The command ended through an exit code, not an exception of ours or a bug."""
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exc_info
    assert "Traceback" not in result.stdout + result.stderr


def ok(result: Result) -> str:
    """Exit 0 with no traceback; returns stdout."""
    no_bug(result)
    assert result.exit_code == 0, (result.stdout, result.stderr)
    return result.stdout


def one_error(result: Result, code: int = 1) -> str:
    """Exit ``code`` with exactly one line on stderr, starting ``error:``."""
    no_bug(result)
    assert result.exit_code == code, (result.stdout, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: ")
    return lines[0]


def usage_error(result: Result) -> str:
    """Exit 2 as Typer reports a usage error; returns stderr as one line of words
    (the message's box and its line wrapping taken out)."""
    no_bug(result)
    assert result.exit_code == 2, (result.stdout, result.stderr)
    return " ".join(result.stderr.translate(_BOX).split())


_BOX = {ord(c): " " for c in "│╭╮╰╯─"}


def rpd_file(
    path: Path,
    robots: list[str],
    *,
    selected: str | None = None,
    params: dict[str, list[tuple[str, str]]] | None = None,
    settings: dict[str, dict[tuple[str, str], str]] | None = None,
    extra: Sequence[LegacyTable] = (),
    binary: bool = False,
) -> Path:
    """Write a small legacy RPD file (XML unless ``binary``) and return its path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tables = [LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in robots))]
    if selected is not None:
        tables.append(LegacyTable("selected_RPD", ("selected_robot",), ((selected,),)))
    for robot, recs in (params or {}).items():
        tables.append(LegacyTable(f"{robot}:global_params", ("param", "value"), tuple(recs)))
    for robot, blocks in (settings or {}).items():
        for (module, alias), config in blocks.items():
            tables.append(LegacyTable(f"{robot}:{module}:{alias}", ("config",), ((config,),)))
    tables.extend(extra)
    doc = LegacyDocument.from_tables(tables)
    path.write_bytes(write_binary(doc) if binary else write_xml(doc))
    return path


def row_counts(store: str) -> dict[str, int]:
    """Every table's row count (history tables included), read with plain SQLAlchemy."""
    engine = sa.create_engine(resolve_url(store))
    try:
        with engine.connect() as conn:
            names = sa.inspect(conn).get_table_names()
            return {
                n: conn.execute(sa.text(f'SELECT count(*) FROM "{n}"')).scalar_one() for n in names
            }
    finally:
        engine.dispose()


def store_content(store: str) -> dict[str, object]:
    """Every table's rows (sorted), and on PostgreSQL the store's sequences and the
    database's large objects: what a statement that writes anything would change."""
    engine = sa.create_engine(resolve_url(store))
    seen: dict[str, object] = {}
    try:
        with engine.connect() as conn:
            for table in sa.inspect(conn).get_table_names():
                rows = conn.exec_driver_sql(f'SELECT * FROM "{table}"').all()
                seen[f"rows {table}"] = sorted(repr(tuple(r)) for r in rows)
            if conn.dialect.name == "postgresql":
                seen["sequences"] = conn.exec_driver_sql(
                    "SELECT sequencename, last_value FROM pg_sequences "
                    "WHERE schemaname = current_schema() ORDER BY 1"
                ).all()
                seen["large objects"] = conn.exec_driver_sql(
                    "SELECT count(*) FROM pg_largeobject_metadata"
                ).scalar_one()
    finally:
        engine.dispose()
    return seen


def settings_sequence(store: str) -> str:
    """The PostgreSQL sequence behind ``module_settings.id`` (attacks name it)."""
    engine = sa.create_engine(resolve_url(store))
    try:
        with engine.connect() as conn:
            return str(
                conn.exec_driver_sql(
                    "SELECT pg_get_serial_sequence('module_settings', 'id')"
                ).scalar_one()
            )
    finally:
        engine.dispose()


def confirm_fields(html: str) -> dict[str, str]:
    """The hidden fields of an editor confirm page's form (``id="confirm"``)."""
    form = re.search(r'<form[^>]*id="confirm"[^>]*>(.*?)</form>', html, re.S)
    assert form, "no confirm form on the page"
    found = re.findall(r'<input type="hidden" name="(\w+)" value="([^"]*)">', form.group(1))
    return {name: html_text.unescape(value) for name, value in found}
