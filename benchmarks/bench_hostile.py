"""Hostile legacy files of issue 13: time and peak RSS of reading each, now and before.

usage: bench_hostile.py [--before SRC] [--timeout S] [--only CASE ...]

Each case is generated in a temporary folder and read with ``read_legacy`` in a
fresh child process, which reports its wall time and peak RSS (its own
``VmHWM``: ``ru_maxrss`` starts at the parent's high-water mark) and the
outcome (the document's size, or the InputError).  The raw baseline, in the
same child before the read, is reading the file's bytes (and inflating a
gzip, chunk by chunk, without keeping it).  ``--before SRC`` reads each case
with the reader of another source tree too (e.g. ``git worktree add
/tmp/before <commit>``), killed after ``--timeout`` seconds; the "issue" column
is what the issue reported.  Limits are the defaults (README "Input limits").

Measured on the 2-core development machine under load from others (before: the
code at faf2411, read from a ``git worktree``):

| case | file | now | before |
| --- | ---: | ---: | ---: |
| 40,000 attributes | 429 KB | 0.56 s, 40 MB | killed at 150 s (issue: 52 s) |
| 16 MB value, fast path | 16.8 MB | 0.60 s, 73 MB | 35.8 s, 2,028 MB |
| 16 MB value + CR byte (tokenizer) | 16.8 MB | 2.04 s, 77 MB | 34.4 s, 2,016 MB |
| gzip bomb, 2.2 GB of zeros | 2.2 MB | 0.21 s, 63 MB | 30.6 s, 2,103 MB |
| zero-field tables claiming 45M records | 207 B | 0.00 s, 63 MB | 1.8 s, 368 MB |
| gzip of a 400 MB binary of empty strings | 389 KB | 0.04 s, 63 MB | killed at 150 s |
| honest 72 MB fleet, CRLF (tokenizer) | 75.5 MB | 70.1 s, 505 MB | 61.2 s, 1,104 MB (ca42007) |

63 MB is the interpreter with the reader imported.
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
import tempfile
import zlib
from collections.abc import Callable
from pathlib import Path

from fleet import fleet_xml

MB = 1 << 20
HEAD = b'<?xml version="1.0" encoding="utf-8"?>\n'
ROOT_OPEN, ROOT_CLOSE = b"<CSimpleDatabase-MRPT-Object>", b"</CSimpleDatabase-MRPT-Object>\n"
_U32 = struct.Struct("<I").pack
_DB = bytes([0x80 | 15]) + b"CSimpleDatabase\0"
_TABLE = bytes([0x80 | 20]) + b"CSimpleDatabaseTable\0"


def _s(b: bytes) -> bytes:
    return _U32(len(b)) + b


def _gz(data: bytes) -> bytes:
    c = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
    return c.compress(data) + c.flush()


def _zeros_gz(total: int) -> bytes:
    """Concatenated gzip members inflating to ``total`` zero bytes (gzread joins members)."""
    chunk = 32 * MB
    return _gz(bytes(chunk)) * (total // chunk) + _gz(bytes(total % chunk))


def wide() -> bytes:
    attrs = b" ".join(b'a%d="v"' % i for i in range(40_000))
    return (
        HEAD + ROOT_OPEN + b"<table " + attrs + b' name="wide"><fields><v/></fields>'
        b"<record><v>x</v></record></table>" + ROOT_CLOSE
    )  # fmt: skip


def value16(cr: bool) -> Callable[[], bytes]:
    def make() -> bytes:
        head = HEAD.replace(b"\n", b"\r\n") if cr else HEAD
        return (
            head + ROOT_OPEN + b'<table name="t"><fields><v/></fields><record><v>'
            + b"0123456789abcdef" * MB + b"</v></record></table>" + ROOT_CLOSE
        )  # fmt: skip

    return make


def bomb() -> bytes:
    """A valid header, a table count, then 2.2 GB of zeros (3 MB of gzip)."""
    return _gz(_DB + _U32(1)) + _zeros_gz(2200 * MB)


def zero_fields() -> bytes:
    """Five tables of no fields claiming 9 million records each: a few bytes."""
    out = _DB + _U32(5)
    for i in range(5):
        out += _s(b"t%d" % i) + _TABLE + _U32(9_000_000) + _U32(0) + b"\x88"
    return out + b"\x88"


def empties() -> bytes:
    """A small gzip of a valid 400 MB binary: 10 million records of 10 empty strings."""
    head = _DB + _U32(1) + _s(b"t") + _TABLE + _U32(10_000_000) + _U32(10)
    head += b"".join(_s(b"f%d" % f) for f in range(10))
    return _gz(head) + _zeros_gz(400_000_000) + _gz(b"\x88\x88")


def fleet_crlf() -> bytes:
    """An honest 20,000-robot fleet (72 MB) saved with CRLF line ends: a CR forces the tokenizer."""
    return fleet_xml(20_000).replace(b"\n", b"\r\n")


#: name, generator, file suffix, what the issue measured before
CASES: list[tuple[str, Callable[[], bytes], str, str]] = [
    ("40,000 attributes", wide, ".db", "52 s"),
    ("16 MB value, fast path", value16(False), ".db", "2 GB (tokenizer)"),
    ("16 MB value + CR byte", value16(True), ".db", "2 GB"),
    ("gzip bomb (2.2 GB)", bomb, ".gz", "2.2 GB RSS"),
    ("zero-field tables, 45M rec.", zero_fields, ".bin", "~1 GB, a minute"),
    ("gzip of 400 MB empty strings", empties, ".gz", "minutes"),
    ("honest 72 MB fleet, CRLF (tokenizer)", fleet_crlf, ".xml", "~1.1 GB"),
]

_CHILD = r"""
import json, resource, sys, time, zlib
before, path = sys.argv[1], sys.argv[2]
if before:
    sys.path.insert(0, before)
    import importers
    sys.modules["rpdstore.importers"] = importers
t = time.perf_counter()
data = open(path, "rb").read()
if data[:2] == b"\x1f\x8b":
    rest = data
    while rest[:2] == b"\x1f\x8b":
        d = zlib.decompressobj(wbits=31)
        while not d.eof:
            d.decompress(d.unconsumed_tail or rest, 1 << 22)
            rest = b""
        rest = d.unused_data
raw = time.perf_counter() - t
del data
from rpdstore.errors import InputError
from rpdstore.importers.csimpledb.files import read_legacy
t = time.perf_counter()
try:
    doc = read_legacy(path).document
    out = f"doc: {len(doc.tables)} tables, {sum(len(x.records) for x in doc.tables):,} records"
except InputError as e:
    out = "InputError: " + e.problem
except MemoryError:
    out = "MemoryError"
took = time.perf_counter() - t
# Its own high-water mark: ru_maxrss would start at the parent's (kept across exec).
hwm = [x for x in open("/proc/self/status") if x.startswith("VmHWM:")]
self_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
rss = (int(hwm[0].split()[1]) if hwm else self_rss) / 1024
print(json.dumps({"raw": raw, "time": took, "rss": rss, "out": out}))
"""


def measure(path: Path, before: str, timeout: float) -> dict[str, object]:
    try:
        done = subprocess.run(
            [sys.executable, "-c", _CHILD, before, str(path)],
            capture_output=True, text=True, timeout=timeout,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return {"time": None, "rss": None, "raw": None, "out": f"killed after {timeout:.0f} s"}
    if done.returncode != 0:
        return {"time": None, "rss": None, "raw": None, "out": done.stderr.strip()[-120:]}
    result: dict[str, object] = json.loads(done.stdout)
    return result


def _fmt(r: dict[str, object]) -> str:
    t, rss = r["time"], r["rss"]
    if not isinstance(t, float) or not isinstance(rss, float):
        return str(r["out"])[:40]
    return f"{t:7.2f} s {rss:7.0f} MB"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--before", default="", help="a source tree of the code before (its root)")
    ap.add_argument("--timeout", type=float, default=180.0)
    ap.add_argument("--only", nargs="*", default=None, help="case numbers (1-based)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for i, (name, make, suffix, issue) in enumerate(CASES, 1):
            if args.only and str(i) not in args.only:
                continue
            path = Path(tmp) / f"case{i}{suffix}"
            path.write_bytes(make())
            size = path.stat().st_size
            now = measure(path, "", args.timeout)
            then = measure(path, args.before, args.timeout) if args.before else None
            raw, took = now["raw"], now["time"]
            ok = isinstance(raw, float) and isinstance(took, float) and raw > 0
            ratio = f"{took / raw:6.0f}x" if ok else ""  # type: ignore[operator]
            rows.append((name, size, now, then, issue, ratio))
            path.unlink()
            print(f"{name}: {size:,} bytes: now {_fmt(now)} ({now['out']})", file=sys.stderr)
            if then is not None:
                print(f"  before {_fmt(then)} ({then['out']})", file=sys.stderr)
    measured = " (measured)" if args.before else ""
    print(f"| case | file | now | vs raw read | before{measured} | issue |")
    print("| --- | ---: | ---: | ---: | ---: | --- |")
    for name, size, now, then, issue, ratio in rows:
        before = _fmt(then) if then is not None else ""
        print(f"| {name} | {size:,} B | {_fmt(now)} | {ratio} | {before} | {issue} |")
    print()
    for name, _size, now, _then, _issue, _ratio in rows:
        print(f"* {name}: {now['out']}")


if __name__ == "__main__":
    main()
