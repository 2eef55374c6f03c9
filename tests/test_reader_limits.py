"""Every legacy-file reader bounded in memory and linear in time, whatever the file claims.

Each hostile input of issue 13 is generated here and read: the outcome is either
the right document or a one-line InputError naming the limit and the option that
lifts it.  Memory is checked without timing anything: the read runs in a child
process under ``RLIMIT_AS`` (its interpreter's own address space plus
300 MB + 3 x the input's size), so a reader that holds many times its input
fails with MemoryError there.
"""

from __future__ import annotations

import re
import sqlite3
import struct
import subprocess
import sys
import typing
import zlib
from pathlib import Path

import pytest
from helpers import RPDSTORE

from rpdstore.cli import _options
from rpdstore.errors import InputError
from rpdstore.importers.csimpledb import limits
from rpdstore.importers.csimpledb.binary import write_binary, write_gzip
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable
from rpdstore.importers.csimpledb.files import decode, read_fleet, read_legacy
from rpdstore.importers.csimpledb.limits import ReadLimits
from rpdstore.importers.csimpledb.reader import read_xml
from rpdstore.importers.csimpledb.writer import write_xml

MB = 1 << 20
HEAD = b'<?xml version="1.0" encoding="utf-8"?>\n'
ROOT_OPEN, ROOT_CLOSE = b"<CSimpleDatabase-MRPT-Object>", b"</CSimpleDatabase-MRPT-Object>\n"
_U32 = struct.Struct("<I").pack
_DB = bytes([0x80 | 15]) + b"CSimpleDatabase\0"
_TABLE = bytes([0x80 | 20]) + b"CSimpleDatabaseTable\0"


def _s(b: bytes) -> bytes:
    return _U32(len(b)) + b


def one_value_xml(value: bytes, *, cr: bool = False) -> bytes:
    head = HEAD.replace(b"\n", b"\r\n") if cr else HEAD  # a CR byte: the tokenizer's file
    return (
        head + ROOT_OPEN + b'<table name="t"><fields><v/></fields><record><v>' + value
        + b"</v></record></table>" + ROOT_CLOSE
    )  # fmt: skip


def zero_field_binary(tables: int, records: int) -> bytes:
    """``tables`` tables of no fields, each claiming ``records`` records: a few bytes each."""
    out = _DB + _U32(tables)
    for i in range(tables):
        out += _s(b"t%d" % i) + _TABLE + _U32(records) + _U32(0) + b"\x88"
    return out + b"\x88"


def empty_strings_binary(records: int, fields: int) -> bytes:
    """A valid stream of one table whose every value is the empty string."""
    out = bytearray(_DB + _U32(1) + _s(b"t") + _TABLE + _U32(records) + _U32(fields))
    for f in range(fields):
        out += _s(b"f%d" % f)
    out += bytes(4 * records * fields)
    return bytes(out + b"\x88\x88")


def gz(data: bytes) -> bytes:
    """One gzip member of ``data`` at the best compression."""
    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    return c.compress(data) + c.flush()


ZEROS = 32 * MB


def gzip_of_zeros(head: bytes, total: int) -> bytes:
    """``head`` then zero bytes up to ``total`` bytes inflated, as concatenated gzip
    members (which gzread, hence the reader, joins): small to build and to store."""
    return gz(head) + gz(bytes(ZEROS)) * ((total - len(head)) // ZEROS + 1)


# -- memory: a child process under RLIMIT_AS ---------------------------------------------

_CHILD = """
import resource, sys
from rpdstore.errors import InputError
from rpdstore.importers.csimpledb import files
from rpdstore.importers.csimpledb.limits import ReadLimits
def vm_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmSize:"):
            return int(line.split()[1])
    return 0
budget = int(sys.argv[2])
if budget:
    base = vm_kib() * 1024
    resource.setrlimit(resource.RLIMIT_AS, (base + budget, base + budget))
kw = dict(arg.split("=") for arg in sys.argv[4:])
lim = ReadLimits(**{k: int(v) for k, v in kw.items()})
try:
    if sys.argv[3] == "fleet":
        files.read_fleet(sys.argv[1], limits=lim)
    else:
        files.read_legacy(sys.argv[1], limits=lim)
    print("doc")
except InputError as e:
    print("error:", e)
"""


def read_bounded(path: Path, n: int, how: str = "legacy", **lims: int) -> str:
    """Read ``path`` in a child allowed 300 MB + 3 ``n`` bytes beyond its start; what it printed."""
    if not Path("/proc/self/status").exists():
        pytest.skip("needs /proc to find the interpreter's own address space")
    budget = 300 * MB + 3 * n
    args = [f"{k}={v}" for k, v in lims.items()]
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), str(budget), how, *args],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout.strip()


# -- one table with tens of thousands of attributes -----------------------------------------


@pytest.mark.parametrize("fast", [True, False], ids=["lxml", "tokenizer"])
def test_a_table_of_40000_attributes_reads(fast: bool) -> None:
    attrs = b" ".join(b'a%d="v"' % i for i in range(40_000))
    data = HEAD + ROOT_OPEN + b"<table " + attrs + b' name="wide"><fields><v/></fields>'
    data += b"<record><v>x</v></record></table>" + ROOT_CLOSE
    doc = read_xml(data, "wide.db", fast=fast)
    assert doc.tables == (LegacyTable("wide", ("v",), (("x",),)),)


# -- a value over libxml2's 10 MB text limit ---------------------------------------------------


@pytest.mark.parametrize("cr", [False, True], ids=["fast-path", "tokenizer"])
def test_a_16_mb_value_reads_within_the_memory_bound(cr: bool, tmp_path: Path) -> None:
    value = b"0123456789abcdef" * MB
    path = tmp_path / "big.db"
    path.write_bytes(one_value_xml(value, cr=cr))
    doc = read_legacy(path).document
    assert doc.tables == (LegacyTable("t", ("v",), ((value.decode(),),)),)
    assert read_bounded(path, path.stat().st_size, "fleet") == "doc"


def test_both_parsers_agree_on_a_huge_value(tmp_path: Path) -> None:
    value = b"y" * (11 * MB)
    data = one_value_xml(value)
    assert read_xml(data, fast=True) == read_xml(data, fast=False)
    # With the text limit lifted, lxml still sends deeper nesting than its default
    # 256 levels to the tokenizer, whose verdict stands: here, 300 levels load.
    deep = data.replace(ROOT_CLOSE, b"<a>" * 300 + b"</a>" * 300 + ROOT_CLOSE)
    assert read_xml(deep, fast=True) == read_xml(deep, fast=False)
    nested = data.replace(ROOT_CLOSE, b"<a>" * 500 + b"</a>" * 500 + ROOT_CLOSE)
    for fast in (True, False):
        with pytest.raises(InputError, match="nested"):
            read_xml(nested, fast=fast)


@pytest.mark.parametrize("cr", [False, True], ids=["fast-path", "tokenizer"])
def test_a_value_over_max_value_is_refused(cr: bool, tmp_path: Path) -> None:
    path = tmp_path / "v.db"
    path.write_bytes(one_value_xml(b"z" * 5000, cr=cr))
    with pytest.raises(InputError) as info:
        read_legacy(path, limits=ReadLimits(max_value=4096))
    message = str(info.value)
    assert message == (
        f"{path}: table 't': a value of 5,000 bytes, over the limit of 4,096 bytes per value "
        "(--max-value lifts it)"
    )
    assert read_legacy(path, limits=ReadLimits(max_value=5000)).document.tables[0].records


# -- gzip bombs ----------------------------------------------------------------------------------


def test_a_gzip_bomb_claiming_a_huge_value_is_refused_before_inflating(tmp_path: Path) -> None:
    # A valid header, then one value claiming 4 GiB, then 2 GiB of zeros.
    head = _DB + _U32(1) + _s(b"t") + _TABLE + _U32(1) + _U32(1) + _s(b"v") + _U32(0xFFFFFFF0)
    path = tmp_path / "bomb.gz"
    path.write_bytes(gzip_of_zeros(head, 2 << 30))
    assert path.stat().st_size < 4 * MB  # inflates to 2 GiB
    out = read_bounded(path, 0)
    assert out.startswith(f"error: {path}: table 't': a value of 4,294,967,280 bytes")
    assert "--max-value" in out


def test_a_gzip_bomb_is_refused_once_it_passes_max_size(tmp_path: Path) -> None:
    # Values of 32 MiB each, valid one by one: only the total gives the bomb away.
    head = _DB + _U32(1) + _s(b"t") + _TABLE + _U32(8) + _U32(1) + _s(b"v")
    zeros = gz(bytes(ZEROS))
    path = tmp_path / "bomb.gz"
    path.write_bytes(gz(head) + (gz(_U32(ZEROS)) + zeros) * 8 + gz(b"\x88\x88"))
    assert path.stat().st_size < MB
    out = read_bounded(path, 100 * MB, max_size=100 * MB)
    assert out == (
        f"error: {path}: gzip stream inflates to more than {100 * MB} bytes "
        "(--max-size lifts the limit)"
    )
    # Under the default limit the same file is a table of eight values.
    (table,) = read_legacy(path).document.tables
    assert [len(v) for (v,) in table.records] == [ZEROS] * 8


def test_gzip_is_read_as_a_stream(tmp_path: Path) -> None:
    doc = LegacyDocument.from_tables(
        [LegacyTable(f"t{i}", ("a", "b"), (("x" * 1000, str(i)),) * 500) for i in range(40)]
    )
    data = write_gzip(write_binary(doc))
    assert decode(data, "s.gz") == ("gzip", doc)
    # A limit below the whole but above each piece the reader pulls in still refuses.
    with pytest.raises(InputError, match="inflates to more than"):
        decode(data, "s.gz", limits=ReadLimits(max_size=len(write_binary(doc)) - 1))


# -- binary streams claiming millions of records -----------------------------------------------


def test_58_bytes_claiming_45_million_records_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "zero.bin"
    path.write_bytes(zero_field_binary(5, 9_000_000))
    assert path.stat().st_size < 300
    out = read_bounded(path, path.stat().st_size)
    assert out == (
        f"error: {path}: table 't0': 9,000,000 records, over the limit of 2,500,000 records "
        "(--max-records lifts it)"
    )


def test_the_record_limit_counts_the_whole_file_not_each_table(tmp_path: Path) -> None:
    path = tmp_path / "zero.bin"
    path.write_bytes(zero_field_binary(3, 2_000_000))  # each table is under the limit
    with pytest.raises(InputError, match="table 't1': 4,000,000 records, over the limit"):
        read_legacy(path)
    doc = read_legacy(path, limits=ReadLimits(max_records=6_000_000)).document
    assert [len(t.records) for t in doc.tables] == [2_000_000] * 3


def test_a_small_gzip_of_a_400_mb_binary_of_empty_strings_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "empty.gz"
    head = empty_strings_binary(0, 10)[:-2].replace(_U32(0) + _U32(10), _U32(10**7) + _U32(10))
    path.write_bytes(gzip_of_zeros(head, 400_000_000) + gz(b"\x88\x88"))
    assert path.stat().st_size < 4 * MB
    out = read_bounded(path, 0)
    assert out.startswith(f"error: {path}: table 't': 10,000,000 records, over the limit")


def test_cells_are_counted_too(tmp_path: Path) -> None:
    path = tmp_path / "wide.bin"
    path.write_bytes(empty_strings_binary(1000, 100))
    with pytest.raises(InputError, match=r"100,000 cells, over the limit of 99,999 cells"):
        read_legacy(path, limits=ReadLimits(max_cells=99_999))
    doc = read_legacy(path).document
    (table,) = doc.tables
    assert len(table.records) == 1000 and table.records[0] == ("",) * 100
    # Records of empty strings share one tuple: 4 bytes a value cost no tuple each.
    assert len({id(r) for r in table.records}) == 1


@pytest.mark.parametrize("fast", [True, False], ids=["lxml", "tokenizer"])
def test_xml_records_and_cells_are_counted(fast: bool) -> None:
    fields = b"".join(b"<f%d/>" % i for i in range(50))
    data = HEAD + ROOT_OPEN + b'<table name="t"><fields>' + fields + b"</fields>"
    data += b"<record/>" * 1000 + b"</table>" + ROOT_CLOSE
    with pytest.raises(InputError, match="1,000 records, over the limit of 999 records"):
        read_xml(data, "x.db", fast=fast, limits=ReadLimits(max_records=999))
    with pytest.raises(InputError, match="50,000 cells, over the limit of 49,999"):
        read_xml(data, "x.db", fast=fast, limits=ReadLimits(max_cells=49_999))
    (table,) = read_xml(data, "x.db", fast=fast).tables
    assert len(table.records) == 1000 and len({id(r) for r in table.records}) == 1


def test_max_size_refuses_a_plain_file(tmp_path: Path) -> None:
    path = tmp_path / "s.db"
    path.write_bytes(one_value_xml(b"x"))
    size = path.stat().st_size
    with pytest.raises(InputError, match=rf"holds {size} bytes, over the limit of 100 bytes"):
        read_fleet(path, limits=ReadLimits(max_size=100))
    assert read_fleet(path, limits=ReadLimits(max_size=size))[1].opaque


# -- the CLI ---------------------------------------------------------------------------------


def rpdstore(*args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([RPDSTORE, *map(str, args)], capture_output=True, text=True, timeout=300)


def test_the_cli_refuses_in_one_line_and_an_option_lifts_the_limit(tmp_path: Path) -> None:
    store = tmp_path / "s.sqlite"
    giant = tmp_path / "giant.bin"
    giant.write_bytes(zero_field_binary(1, 6_000_000))  # over the default 2,500,000
    done = rpdstore("--db", store, "import", giant)
    assert done.returncode == 1 and done.stderr.splitlines() == [
        f"error: {giant}: table 't0': 6,000,000 records, over the limit of 2,500,000 records "
        "(--max-records lifts it)"
    ]
    assert not store.exists()  # the store the failed import created is gone again
    # The same mechanism, at a size that imports quickly: 2,000 records.
    path = tmp_path / "many.bin"
    path.write_bytes(zero_field_binary(1, 2000))
    for command in (["import", path], ["import", "--dry-run", path], ["legacy", "dump", path]):
        done = rpdstore("--db", store, *command, "--max-records", "1999")
        assert done.returncode == 1, (command, done.stdout, done.stderr)
        lines = done.stderr.splitlines()
        assert len(lines) == 1 and "--max-records lifts it" in lines[0], (command, lines)
        assert not store.exists()
    done = rpdstore("--db", store, "import", "--max-records", "2000", path)
    assert done.returncode == 0, done.stderr
    with sqlite3.connect(store) as conn:
        before = conn.execute("SELECT count(*) FROM changeset").fetchone()
    # The store is unchanged by a refused sync (of the file, changed) or diff.
    path.write_bytes(zero_field_binary(1, 2001))
    for command in (["sync", path], ["diff", "store", path]):
        done = rpdstore("--db", store, *command, "--max-records", "2000")
        assert done.returncode == 1, (command, done.stdout, done.stderr)
        assert len(done.stderr.splitlines()) == 1 and "--max-records" in done.stderr
    done = rpdstore("--db", store, "diff", "store", path, "--max-records", "2001")
    assert done.returncode == 3, done.stderr  # read, and it differs from the store
    with sqlite3.connect(store) as conn:
        assert conn.execute("SELECT count(*) FROM changeset").fetchone() == before


def test_the_options_show_the_library_defaults() -> None:
    shown = {
        "max_size": "1 GiB",
        "max_records": f"{limits.MAX_RECORDS:,}",
        "max_cells": f"{limits.MAX_CELLS:,}",
        "max_value": "64 MiB",
    }
    assert limits.MAX_SIZE == 1 << 30 and limits.MAX_VALUE == 64 << 20
    for name, option in [
        ("max_size", _options.MaxSizeOption),
        ("max_records", _options.MaxRecordsOption),
        ("max_cells", _options.MaxCellsOption),
        ("max_value", _options.MaxValueOption),
    ]:
        info = typing.get_args(option)[1]
        assert info.show_default == shown[name]
        assert info.default == "--" + re.sub("_", "-", name)


def test_limits_reach_the_bulk_reader_process() -> None:
    lim = ReadLimits(max_records=7, max_cells=8)
    env = {limits.ENV: limits.to_env(lim)}
    code = "from rpdstore.importers.csimpledb import limits; print(limits.current())"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert done.stdout.strip() == repr(lim)


# -- an honest fleet that must take the tokenizer ------------------------------------------


def _fleet(robots: int) -> LegacyDocument:
    """A fleet shaped like benchmarks/fleet.py's: a list and ~10 small tables per robot."""
    names = [f"R{i:05d}" for i in range(robots)]
    tables = [LegacyTable("RPD_list", ("robot_name",), tuple((r,) for r in names))]
    for i, r in enumerate(names):
        params = (("shape_2D", f"[ -0.{i % 7}0 0.40; 0.3{i % 9} 0.20 ]"), ("model", "SENA"))
        tables.append(LegacyTable(f"{r}:global_params", ("param", "value"), params))
        for m in range(10):
            lines = [f"// block {m} of {r}", f"[module{m}]"]
            lines += [f"key_{k} = {(i * 31 + m * 7 + k) % 1000 / 7:.3f}" for k in range(6)]
            tables.append(LegacyTable(f"{r}:HAD_{m}:0", ("config",), (("\n".join(lines),),)))
    return LegacyDocument.from_tables(tables)


def test_an_honest_crlf_fleet_takes_the_tokenizer_within_the_memory_bound(tmp_path: Path) -> None:
    """Saved with CRLF line ends, a fleet must take the tokenizer: its tables are read
    as they end, not kept as a tree (fifteen times the file: a 72 MB fleet took 1.1 GB)."""
    # What it reads, on a small fleet: the CRs stay in the values (trimming only takes
    # them at the ends), and the fast path falls back (a CR blocks it).
    small = _fleet(40)
    crlf = LegacyDocument.from_tables(
        [
            LegacyTable(
                t.name,
                t.fields,
                tuple(tuple(v.replace("\n", "\r\n") for v in r) for r in t.records),
            )
            for t in small.tables
        ]
    )
    assert read_xml(write_xml(small).replace(b"\n", b"\r\n"), fast=True) == crlf
    # Its memory, on a fleet big enough that a whole tree would pass the bound (the
    # child reads it with the import's reader, so this is one tokenizer pass, not two).
    data = write_xml(_fleet(12_000)).replace(b"\n", b"\r\n")
    assert len(data) > 20 * MB
    path = tmp_path / "crlf.xml"
    path.write_bytes(data)
    assert read_bounded(path, len(data), "fleet") == "doc"


def test_tables_read_as_they_end_keep_mrpts_rules() -> None:
    """Records that are not one cell per field, tables under a nested root, and
    errors: the compacted tables give what the whole tree gave (lxml agrees)."""
    body = (
        b'<table name="odd"><!-- c --><fields><a/><B/><a/><c/></fields>'
        b"<record><c>3</c><A>1<!-- x -->2</A><a>no</a><b><i>in</i>out</b></record>"
        b"<RECORD/><record><b>x</b></record><Fields><z/></Fields></table>"
        b'<table name="two"><fields><f/></fields><record><f>&amp;</f></record></table>'
        b'<table name="late"><record><f>before fields</f></record><fields><f/></fields></table>'
    )
    head = b'<?xml version="1.0"?>'
    for data in (
        head + b"<CSimpleDatabase-MRPT-Object>" + body + b"</CSimpleDatabase-MRPT-Object>",
        # No declaration beside it: the element around the root is what MRPT looks into.
        b"<r><CSimpleDatabase-MRPT-Object>" + body + b"</CSimpleDatabase-MRPT-Object></r>",
    ):
        doc = read_xml(data, fast=False)
        assert read_xml(data, fast=True) == doc
        odd = doc.table("odd")
        assert odd is not None and odd.fields == ("a", "B", "a", "c")
        assert odd.records == (("12", "out", "12", "3"), ("", "", "", ""), ("", "x", "", ""))
        assert doc.table("two") == LegacyTable("two", ("f",), (("&",),))
        assert doc.table("late") == LegacyTable("late", ("f",), (("before fields",),))
    # A table without a name is refused with its line, unless a parse error follows.
    nameless = head + b"<CSimpleDatabase-MRPT-Object>\n<table/>\n</CSimpleDatabase-MRPT-Object>"
    with pytest.raises(InputError, match="no name attribute") as e:
        read_xml(nameless, fast=False)
    assert e.value.line == 2
    with pytest.raises(InputError, match="Unmatched end tag"):
        read_xml(nameless + b"</x>", fast=False)
