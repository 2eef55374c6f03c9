"""Build the fuzzers' seed corpora, fuzz/corpus/<harness>/, from tests/fixtures.

    python fuzz/seeds.py [--max-len 1024]

* xml: every legacy XML file of tests/fixtures (vectors, quirks, invalid files);
  a file over ``--max-len`` is cut into several small valid documents of a few
  of its tables and records each (written by our writer), so that the fuzzer,
  which truncates longer inputs, starts from whole files;
* binary: every ``.bin`` and ``.bin.gz`` fixture, and every XML seed that reads
  written as an MRPT binary stream and as its gzip container;
* ini: every distinct settings text (a value holding ``=``) of the fixtures.

Seeds are added to what the folders hold (the units fuzzing found stay); the
corpora are not committed (fuzz/.gitignore): only this script and
the minimized crash inputs of fuzz/crashes/ are.  Names are content hashes, so
a rebuild gives the same files.
"""

from __future__ import annotations

import argparse
import hashlib
from collections.abc import Iterator
from pathlib import Path

from rpdstore.errors import InputError
from rpdstore.importers.csimpledb.binary import read_binary, write_binary, write_gzip
from rpdstore.importers.csimpledb.document import LegacyDocument, LegacyTable, to_bytes
from rpdstore.importers.csimpledb.files import decode
from rpdstore.importers.csimpledb.reader import read_xml
from rpdstore.importers.csimpledb.writer import write_xml

HERE = Path(__file__).resolve().parent
FIXTURES = HERE.parent / "tests" / "fixtures"
HARNESSES = ("xml", "binary", "ini")
DEFAULT_MAX_LEN = 1024


def fixture_files() -> Iterator[Path]:
    """Every legacy file of the fixtures (not their .json/.txt descriptions)."""
    for p in sorted(FIXTURES.rglob("*")):
        if p.is_file() and p.suffix in (".db", ".bin", ".gz"):
            yield p


def _small_documents(doc: LegacyDocument, max_len: int) -> Iterator[bytes]:
    """Small XML documents of a few tables each, cut to three records a table."""
    batch: list[LegacyTable] = []
    for t in doc.tables:
        cut = LegacyTable(t.name, t.fields, t.records[:3])
        trial = write_xml(LegacyDocument.from_tables([*batch, cut]))
        if len(trial) > max_len and batch:
            yield write_xml(LegacyDocument.from_tables(batch))
            batch = []
        batch.append(cut)
    if batch:
        yield write_xml(LegacyDocument.from_tables(batch))


#: XML seeds this small are made too: the XML harness runs best at -max_len=256.
TINY = 256


def _tiny_documents(doc: LegacyDocument) -> Iterator[bytes]:
    """One document per distinct field list: its first table's first record, values
    cut to 8 characters and trimmed (so the writer needs no ``&#32;``, which would
    send the file past the lxml fast path)."""
    shapes: set[tuple[str, ...]] = set()
    for t in doc.tables:
        if t.fields in shapes:
            continue
        shapes.add(t.fields)
        records = tuple(tuple(v[:8].strip() for v in r) for r in t.records[:1])
        xml = write_xml(LegacyDocument.from_tables([LegacyTable(t.name, t.fields, records)]))
        if len(xml) <= TINY:
            yield xml


def seeds(max_len: int) -> dict[str, set[bytes]]:
    out: dict[str, set[bytes]] = {h: set() for h in HARNESSES}
    docs: list[LegacyDocument] = []
    for p in fixture_files():
        data = p.read_bytes()
        try:
            fmt, doc = decode(data)
        except InputError:
            fmt, doc = "xml" if p.suffix == ".db" else "binary", None
        if doc is not None:
            docs.append(doc)
        if fmt == "xml":
            if len(data) <= max_len:
                out["xml"].add(data)
            elif doc is not None:
                out["xml"].update(_small_documents(doc, max_len))
            if doc is not None:
                out["xml"].update(_tiny_documents(doc))
        elif len(data) <= max_len:
            out["binary"].add(data)
    for xml in list(out["xml"]):
        try:
            doc = read_xml(xml, fast=False)
        except InputError:
            continue
        raw = write_binary(doc)
        if read_binary(raw) == doc:
            out["binary"].update(b for b in (raw, write_gzip(raw)) if len(b) <= max_len)
    for doc in docs:
        for t in doc.tables:
            for r in t.records:
                for v in r:
                    b = to_bytes(v)
                    if "=" in v and len(b) <= max_len:
                        out["ini"].add(b)
    return out


def build(corpus: Path, max_len: int) -> dict[str, int]:
    counts = {}
    for harness, found in seeds(max_len).items():
        folder = corpus / harness
        folder.mkdir(parents=True, exist_ok=True)  # units a fuzzer found there stay
        for data in found:
            (folder / hashlib.sha1(data).hexdigest()).write_bytes(data)
        counts[harness] = len(found)
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--max-len", type=int, default=DEFAULT_MAX_LEN, help="largest seed (libFuzzer -max_len)"
    )
    ap.add_argument("--corpus", type=Path, default=HERE / "corpus", help="where to build")
    args = ap.parse_args()
    for harness, n in build(args.corpus, args.max_len).items():
        print(f"{harness}: {n} seeds in {args.corpus / harness}")


if __name__ == "__main__":
    main()
