"""PostgreSQL's side of read-only SQL that no query can bend: a reader per store, and
an allow-list of the functions a query may reach.

**A reader role per store.**  Stores on PostgreSQL live in a schema each, and
the query runs as the store's own role (:func:`reader_role`: NOLOGIN, USAGE and
SELECT on that one schema and nothing more), so one store's ``rpdstore sql``
cannot read another store's tables in the same database.  Earlier versions
had one role, ``rpdstore_reader``, for every store; setting up a store's own
reader takes that role's rights on the store's schema away (``REVOKE``), so an
existing store upgrades on its first query and needs no migration.

**Functions, checked on the parsed query.**  Read-only transactions and
SELECT-only grants stop writes to tables, not functions that act beside them:
``pg_logical_emit_message()`` writes to the WAL, ``pg_advisory_lock()`` on the
writers' key stops every writer, ``pg_notify``, ``set_config``, ``nextval``,
large objects, server files and signals to other sessions.  PUBLIC may run
most functions, and REVOKE from PUBLIC would change the user's cluster, so the
role's privileges cannot stop them.  A deny-list would have to name every
such function of every version and extension; an allow-list fails closed.  So
the query becomes the body of a SQL function (``BEGIN ATOMIC``), which the
server stores parsed, every name resolved: each function, operator (its
function), aggregate, window function, relation and type the query reaches is
an OID in that tree, whatever the text looked like.  Each must be allowed
(:data:`ALLOWED`): built into PostgreSQL (``pg_catalog``, an OID below 16384),
and not volatile (volatile is how PostgreSQL marks a function with effects),
or one of a few volatile ones without effects; and not one of the few stable
ones with effects (:data:`DENIED`).  Views outside the system schemas are
checked through their own stored tree, and so are domains' CHECK constraints
and row-security policies, all of which run inside a query.  Functions of the
store's schema (or of an extension) are refused: their body is not checked.
"""

from __future__ import annotations

import hashlib
import re
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rpdstore.db.readonly import refused
from rpdstore.errors import InputError, StoreError

if TYPE_CHECKING:
    import psycopg
    from psycopg.pq.abc import PGresult

#: The role earlier versions shared between every store.
SHARED_READER = "rpdstore_reader"
#: Advisory lock serialising the reader's setup ("rpdr"); not the writers' lock.
_SETUP_LOCK = 0x72706472
_NAME_BYTES = 63  # NAMEDATALEN - 1

#: Volatile built-ins that have no effect beyond their answer (pg_sleep is
#: bounded by the statement's time limit).
VOLATILE_ALLOWED = (
    "random",
    "random_normal",
    "clock_timestamp",
    "timeofday",
    "gen_random_uuid",
    "pg_sleep",
    "pg_sleep_for",
    "pg_sleep_until",
)
#: Stable or immutable built-ins that act all the same: they assign a
#: transaction id, or run SQL of their own, which nothing here checks.
DENIED = (
    "txid_current",
    "pg_current_xact_id",
    "ts_rewrite",
    "ts_stat",
    "query_to_xml",
    "query_to_xmlschema",
    "query_to_xml_and_xmlschema",
    "cursor_to_xml",
    "cursor_to_xmlschema",
    "table_to_xml",
    "table_to_xmlschema",
    "table_to_xml_and_xmlschema",
    "schema_to_xml",
    "schema_to_xmlschema",
    "schema_to_xml_and_xmlschema",
    "database_to_xml",
    "database_to_xmlschema",
    "database_to_xml_and_xmlschema",
)
#: The functions of ``oids`` (``%s``) that are not allowed, by signature.
_NOT_ALLOWED = """
SELECT p.oid::regprocedure::text FROM pg_proc p
WHERE p.oid = ANY(%s::oid[]) AND NOT (
  p.oid < 16384 AND p.pronamespace = 'pg_catalog'::regnamespace
  AND (p.provolatile <> 'v' OR p.proname = ANY(%s)) AND p.proname <> ALL(%s))
ORDER BY 1
"""
ALLOWED = "built-in (pg_catalog), not volatile, not in DENIED; or in VOLATILE_ALLOWED"

_READY = """
SELECT r.oid IS NOT NULL,
       r.rolsuper OR r.rolcreaterole OR r.rolcreatedb OR r.rolreplication OR r.rolbypassrls
         OR EXISTS (SELECT FROM pg_auth_members m WHERE m.member = r.oid),
       has_schema_privilege(r.oid, s.oid, 'USAGE') AND NOT EXISTS (
         SELECT FROM pg_class c WHERE c.relnamespace = s.oid
         AND c.relkind IN ('r', 'p', 'v', 'm', 'f')
         AND NOT has_table_privilege(r.oid, c.oid, 'SELECT')),
       has_database_privilege(r.oid, current_database(), 'TEMPORARY'),
       pg_has_role(current_user, r.oid, 'MEMBER'),
       s.nspname, current_database(),
       coalesce((SELECT has_schema_privilege(o.oid, s.oid, 'USAGE') OR EXISTS (
         SELECT FROM pg_class c WHERE c.relnamespace = s.oid
         AND has_table_privilege(o.oid, c.oid, 'SELECT'))
         FROM pg_roles o WHERE o.rolname = %(shared)s), false)
FROM pg_namespace s LEFT JOIN pg_roles r ON r.rolname = %(reader)s
WHERE s.nspname = current_schema()
"""

#: Type names for the reader function's signature; True for a pseudo-type
#: (void...) that a function cannot return.
_TYPES = """
SELECT format_type(x.o, x.m), t.typtype = 'p' AND x.o <> 'record'::regtype
FROM unnest(%s::oid[], %s::int4[]) WITH ORDINALITY AS x(o, m, n)
JOIN pg_type t ON t.oid = x.o ORDER BY x.n
"""


def reader_role(schema: str) -> str:
    """The reader role of the store in ``schema``: ``rpdstore_reader_<schema>``.

    A name past PostgreSQL's 63 bytes keeps its start and ends with a hash of
    the whole schema name, so two long names still get two roles.
    """
    name = f"{SHARED_READER}_{schema}"
    if len(name.encode()) <= _NAME_BYTES:
        return name
    digest = hashlib.sha256(schema.encode()).hexdigest()[:10]
    head = name.encode()[: _NAME_BYTES - len(digest) - 1].decode(errors="ignore")
    return f"{head}_{digest}"


def reader_ready(conn: psycopg.Connection[Any], shown: str) -> str | None:
    """The store's reader role, set up first if needed and allowed; None if it cannot be."""
    import psycopg
    from psycopg import sql

    schema = conn.execute("SELECT current_schema()").fetchone()
    if schema is None or schema[0] is None:
        raise StoreError(
            f"store {shown}: no schema of its search_path exists; create it first "
            "(CREATE SCHEMA ...)"
        )
    reader = reader_role(schema[0])

    def check() -> tuple[bool, list[str], dict[str, sql.Composable]]:
        row = conn.execute(_READY, {"reader": reader, "shared": SHARED_READER}).fetchone()
        if row is None:  # the schema went away meanwhile
            raise StoreError(f"store {shown}: its schema {schema[0]!r} no longer exists")
        exists, too_strong, can_read, can_temp, is_member, name, database, shared = row
        if too_strong:
            raise StoreError(
                f"role {reader} may do more than read (superuser, CREATE..., or member of a "
                "role): revoke that, or drop the role and rpdstore creates it again"
            )
        steps = (
            [] if exists else ["CREATE ROLE {r} NOLOGIN NOINHERIT", "COMMENT ON ROLE {r} IS {c}"]
        )
        steps += [
            "GRANT USAGE ON SCHEMA {s} TO {r}",
            "GRANT SELECT ON ALL TABLES IN SCHEMA {s} TO {r}",
        ]
        steps += [] if can_temp else ["GRANT TEMPORARY ON DATABASE {d} TO {r}"]
        steps += [] if is_member else ["GRANT {r} TO CURRENT_USER"]
        if shared:  # the role of earlier versions keeps no right on this store
            steps += [
                "REVOKE ALL ON ALL TABLES IN SCHEMA {s} FROM {o}",
                "REVOKE USAGE ON SCHEMA {s} FROM {o}",
            ]
        names = {
            "r": sql.Identifier(reader),
            "o": sql.Identifier(SHARED_READER),
            "s": sql.Identifier(name),
            "d": sql.Identifier(database),
            "c": sql.Literal(f"rpdstore: runs 'rpdstore sql' queries (SELECT on schema {name})"),
        }
        return bool(exists and can_read and can_temp and is_member and not shared), steps, names

    ready, steps, names = check()
    if ready:
        return reader
    for attempt in range(5):  # again when another process changed the roles meanwhile
        try:
            with conn.transaction():
                conn.execute("SELECT pg_advisory_xact_lock(%s, 0)", [_SETUP_LOCK])
                for step in steps:
                    conn.execute(sql.SQL(step).format(**names))
            break
        except psycopg.errors.InsufficientPrivilege:  # no CREATEROLE, not the owner...
            return None
        except (psycopg.errors.DuplicateObject, psycopg.errors.UniqueViolation):
            ready, steps, names = check()
        except psycopg.errors.InternalError_:
            # "tuple concurrently updated": a catalog row (the roles', the
            # database's) changed under a GRANT by another session, which our
            # setup lock does not serialise (a DBA's GRANT, a DROP ROLE).
            if attempt == 4:
                raise
            time.sleep(0.05 * (attempt + 1))
            ready, steps, names = check()
    return reader if check()[0] else None  # a GRANT on what one may not grant only warns


def reader_function(
    conn: psycopg.Connection[Any],
    shown: str,
    reader: str | None,
    query: str,
    columns: Sequence[str],
    described: PGresult,
    checked: Callable[[PGresult, str], PGresult],
) -> str:
    """Create the function that runs ``query`` (as ``reader``, else as the user), check
    every function it reaches, and return the SQL that calls it.

    Creating it runs nothing of the query: the body is parsed and stored.
    """
    from psycopg import sql

    n_cols, n_params = described.nfields, described.nparams
    oids = [described.ftype(i) for i in range(n_cols)] + [
        described.param_type(i) for i in range(n_params)
    ]
    mods = [described.fmod(i) for i in range(n_cols)] + [-1] * n_params
    types = conn.execute(_TYPES, [oids, mods]).fetchall()
    for i, (name, pseudo) in enumerate(types[:n_cols]):
        if pseudo:
            raise InputError(
                shown,
                f"column {i + 1} ({columns[i]}) is of type {name}, which cannot be "
                "returned; cast it, e.g. ::text",
            )
    args = ", ".join(name for name, _ in types[n_cols:])
    # SECURITY DEFINER, created by the reader: the query runs as the reader,
    # and PostgreSQL refuses any change of role inside it.  STABLE: it refuses
    # any data-changing statement.  In pg_temp: it ends with the session.
    definer = "SECURITY DEFINER" if reader is not None else "SECURITY INVOKER"
    create = (
        f"CREATE FUNCTION pg_temp.rpdstore_read({args}) RETURNS SETOF record "
        f"LANGUAGE sql STABLE {definer} BEGIN ATOMIC\n{query}\n; END"
    )
    pg = conn.pgconn
    encoding = conn.info.encoding
    with conn.transaction():
        if reader is not None:
            conn.execute(sql.SQL("SET LOCAL ROLE {}").format(sql.Identifier(reader)))
        # exec_params: the extended protocol, one statement only, whatever the text.
        checked(pg.exec_params(create.encode(encoding), []), shown)
        row = conn.execute(
            "SELECT oid, prosqlbody::text FROM pg_proc "
            "WHERE pronamespace = pg_my_temp_schema() AND proname = 'rpdstore_read'"
        ).fetchone()
        assert row is not None  # just created, in this transaction
        reached = _reached_functions(conn, row[1])
        lists = [sorted(reached), list(VOLATILE_ALLOWED), list(DENIED)]
        bad = conn.execute(_NOT_ALLOWED, lists).fetchall()
    if bad:
        raise refused(
            shown,
            f"call {bad[0][0]}",
            "only built-in functions without side effects may run",
        )
    result_types = ", ".join(f"c{i + 1} {name}" for i, (name, _) in enumerate(types[:n_cols]))
    placeholders = ", ".join(f"${i + 1}" for i in range(n_params))
    return f"SELECT * FROM pg_temp.rpdstore_read({placeholders}) AS r({result_types})"


# -- what a stored query tree reaches ------------------------------------------------

# A node tree prints every OID as ``:field N`` (lists as ``:opnos (o N N)``);
# names and strings come escaped (``:resname :funcid\ 1``), constants as bytes.
_FUNCTIONS = re.compile(r":(?:funcid|opfuncid|aggfnoid|winfnoid) (\d+)")
_OPERATORS = re.compile(r":(?:opno|eqop|sortop) (\d+)|:opnos \(o ([\d ]+)\)")
_RELATIONS = re.compile(r":relid (\d+)")
_TYPES_IN_TREE = re.compile(r":\w*typ(?:e|id) (\d+)")

_OPERATOR_CODE = "SELECT oprcode::oid FROM pg_operator WHERE oid = ANY(%s::oid[])"
#: Trees that run inside a query on these relations: a view's rule (outside the
#: system schemas, whose views are PostgreSQL's own) and row-security policies.
_RELATION_TREES = """
SELECT r.ev_action::text FROM pg_rewrite r JOIN pg_class c ON c.oid = r.ev_class
WHERE r.ev_class = ANY(%(o)s::oid[])
  AND c.relnamespace NOT IN ('pg_catalog'::regnamespace, 'information_schema'::regnamespace)
UNION ALL
SELECT concat(p.polqual::text, ' ', p.polwithcheck::text)
FROM pg_policy p JOIN pg_class c ON c.oid = p.polrelid
WHERE p.polrelid = ANY(%(o)s::oid[]) AND c.relrowsecurity
"""
#: Domains' CHECK constraints, and the types domains are made of.
_TYPE_TREES = """
SELECT conbin::text, NULL::oid FROM pg_constraint
WHERE contypid = ANY(%(o)s::oid[]) AND conbin IS NOT NULL
UNION ALL
SELECT NULL, typbasetype FROM pg_type WHERE oid = ANY(%(o)s::oid[]) AND typtype = 'd'
"""


def _reached_functions(conn: psycopg.Connection[Any], tree: str) -> set[int]:
    """Every function the query tree ``tree`` can run, through what it reads too."""
    functions: set[int] = set()
    seen_relations: set[int] = set()
    seen_types: set[int] = set()
    trees = [tree]
    while trees:
        operators: set[int] = set()
        relations: set[int] = set()
        types: set[int] = set()
        for text in trees:
            functions.update(map(int, _FUNCTIONS.findall(text)))
            for one, several in _OPERATORS.findall(text):
                operators.update(map(int, (one or several).split()))
            relations.update(map(int, _RELATIONS.findall(text)))
            types.update(map(int, _TYPES_IN_TREE.findall(text)))
        if operators:
            functions.update(r[0] for r in conn.execute(_OPERATOR_CODE, [sorted(operators)]))
        relations -= seen_relations
        seen_relations |= relations
        trees = []
        if relations:
            trees += [r[0] for r in conn.execute(_RELATION_TREES, {"o": sorted(relations)})]
        while types - seen_types:  # domains of domains
            new = types - seen_types
            seen_types |= new
            for check, base in conn.execute(_TYPE_TREES, {"o": sorted(new)}):
                if check is not None:
                    trees.append(check)
                if base is not None:
                    types.add(base)
    functions.discard(0)
    return functions
