"""``rpdstore db``: the store's schema revision, and copying a store to another database."""

from __future__ import annotations

from typing import Annotated

import typer

from rpdstore.cli._context import Options, store_of
from rpdstore.cli._errors import cli_errors, fail
from rpdstore.cli._options import DbOption

# The db commands import rpdstore.db (SQLAlchemy, Alembic) when they run, not when
# the CLI loads: 'rpdstore --help' and the read commands need neither.

app = typer.Typer(
    no_args_is_help=True,
    help="Manage the store's schema (Alembic migrations) and copy it to another database.",
)


def _url(ctx: typer.Context) -> str:
    return store_of(ctx).url


def _wait(ctx: typer.Context) -> float:
    root = ctx.find_root()
    return root.obj.wait if isinstance(root.obj, Options) else Options().wait


@app.command()
def upgrade(ctx: typer.Context, db: DbOption = None) -> None:
    """Create the store or migrate it to the newest schema.

    Example: rpdstore --db fleet.sqlite db upgrade
    """
    from rpdstore.db import migrate
    from rpdstore.db.engine import display_name

    with cli_errors():
        url = _url(ctx)
        engine = migrate.open_engine(url, create=True, wait=_wait(ctx))
        try:
            before = migrate.current_revision(engine)
            migrate.upgrade(engine)
            after = migrate.current_revision(engine)
        finally:
            engine.dispose()
        name = display_name(url)
        if before == after:
            typer.echo(f"{name}: already at {after} (head)")
        else:
            typer.echo(f"{name}: upgraded from {before or 'empty'} to {after}")


def _revisions(ctx: typer.Context) -> tuple[str, str | None, str]:
    """(store URL, its revision or None when empty, the code's head revision)."""
    from rpdstore.db import migrate

    url = store_of(ctx).url
    engine = migrate.open_engine(url, wait=_wait(ctx), read_only=True)
    try:
        return url, migrate.current_revision(engine), migrate.head_revision()
    finally:
        engine.dispose()


@app.command()
def current(ctx: typer.Context, db: DbOption = None) -> None:
    """Print the store's schema revision and the code's head revision.

    Example: rpdstore db current
    """
    from rpdstore.db import migrate
    from rpdstore.db.engine import display_name

    with cli_errors():
        url, rev, head = _revisions(ctx)
        if rev == head:
            state = "head"
        elif rev is None or rev in migrate.known_revisions():
            state = f"behind head {head}: run 'rpdstore db upgrade'"
        else:
            state = f"not a revision this rpdstore knows, head is {head}: a newer rpdstore's?"
        typer.echo(f"{display_name(url)}: {rev or 'empty'} ({state})")


@app.command()
def check(ctx: typer.Context, db: DbOption = None) -> None:
    """Exit 0 if the store is at head, 3 if it needs 'rpdstore db upgrade'.

    Example: rpdstore db check || rpdstore db upgrade
    """
    from rpdstore.db.engine import display_name

    with cli_errors():
        url, rev, head = _revisions(ctx)
        if rev != head:
            raise fail(
                f"store {display_name(url)} is at {rev or 'no revision (empty)'}, code expects "
                f"{head}: run 'rpdstore db upgrade'",
                3,
            )
        typer.echo(f"{display_name(url)}: at head ({head})")


@app.command()
def copy(
    ctx: typer.Context,
    source: Annotated[str, typer.Argument(help="The store to copy: a SQLite path or a URL.")],
    target: Annotated[str, typer.Argument(help="A new or empty store: a SQLite path or a URL.")],
) -> None:
    """Copy a whole store (every table, ids included) into a new or empty store.

    The target is created and migrated to the newest schema, and filled in one
    transaction: a copy that fails leaves it as it was.  A target holding any
    rows is refused.  Both stores are named here; --db is not used.

    Example: rpdstore db copy fleet.sqlite postgresql+psycopg://rpd@dbhost/fleet
    """
    from rpdstore.db.copy import copy_store

    with cli_errors():
        typer.echo(str(copy_store(source, target, wait=_wait(ctx))))
