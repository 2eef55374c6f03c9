"""What each fuzz harness asserts about one input, without atheris.

The harnesses (``fuzz_*.py``) call these under atheris; ``tests/test_fuzz_corpus.py``
replays the seeds and every saved crash input through the very same functions.
Each raises :class:`Finding` (or lets an unexpected exception through) when the
input shows a bug, and returns quietly otherwise.

The contract checked, for every reader:

* it returns, or raises :class:`rpdstore.errors.InputError` (the ``.ini`` reader
  raises nothing at all: every text is some set of entries; the settings-key
  editor may raise :class:`rpdstore.errors.EditError`, which the CLI shows as
  one line);
* the growth of the process's peak RSS while it runs stays within the bound of
  issue 13: 300 MB + 3 x the input size (after decompression).

and per reader the properties listed in ``fuzz/README.md``.
"""

from __future__ import annotations

import atexit
import inspect
import os
import re
import tempfile
import zlib
from collections.abc import Callable
from typing import Any, TypeVar, cast

from rpdstore import ini
from rpdstore.edit import set_ini_value
from rpdstore.errors import EditError, InputError
from rpdstore.importers.csimpledb import reader
from rpdstore.importers.csimpledb.binary import read_binary, write_binary
from rpdstore.importers.csimpledb.document import LegacyDocument
from rpdstore.importers.csimpledb.files import decode

MB = 1 << 20
T = TypeVar("T")


class Finding(AssertionError):
    """The input shows a bug: the message says which property failed.

    ``kind`` names the bug for the harnesses' ``--tolerate`` (a known finding,
    waiting for its fix, need not stop a long run).
    """

    def __init__(self, message: str, kind: str = "finding") -> None:
        super().__init__(message)
        self.kind = kind


# -- memory ---------------------------------------------------------------------------


class _Peak:
    """The process's RSS and peak RSS from /proc (Linux), through descriptors kept open.

    Writing ``5`` to ``/proc/self/clear_refs`` (Linux >= 4.0) resets the peak
    (VmHWM) to the current RSS, so the peak of one call can be measured.
    """

    def __init__(self) -> None:
        try:
            self.status = os.open("/proc/self/status", os.O_RDONLY)
            self.clear = os.open("/proc/self/clear_refs", os.O_WRONLY)
            self.reset()
        except OSError:
            self.status = self.clear = -1

    @property
    def works(self) -> bool:
        return self.clear >= 0

    def reset(self) -> None:
        os.write(self.clear, b"5")

    def kb(self) -> tuple[int, int]:
        """(VmRSS, VmHWM) in kB."""
        text = os.pread(self.status, 8192, 0)
        return self._field(text, b"VmRSS:"), self._field(text, b"VmHWM:")

    @staticmethod
    def _field(text: bytes, name: bytes) -> int:
        at = text.index(name) + len(name)
        return int(text[at : text.index(b"k", at)])


_PEAK = _Peak()


def memory_bound(n: int) -> int:
    """Issue 13's bound on a reader's memory for ``n`` input bytes."""
    return 300 * MB + 3 * n


def bounded(
    what: str,
    size: Callable[[], int],
    call: Callable[[], T],
    *,
    bound: Callable[[int], int] = memory_bound,
) -> T:
    """``call()``, with a :class:`Finding` if it grew peak RSS past ``bound(size())``.

    ``size`` is asked afterwards (a gzip's inflated size is known only then).
    Where the peak cannot be reset (not Linux), nothing is measured: the
    harnesses then rely on libFuzzer's ``-rss_limit_mb`` alone.
    """
    if not _PEAK.works:
        return call()
    _PEAK.reset()
    before = _PEAK.kb()[0]
    try:
        return call()
    finally:
        grown = (_PEAK.kb()[1] - before) * 1024
        if grown > bound(size()):
            raise Finding(f"{what}: peak RSS grew by {grown // MB} MB, over the bound", "memory")


# -- XML ------------------------------------------------------------------------------


def _outcome(call: Callable[[], LegacyDocument]) -> LegacyDocument | InputError:
    try:
        return call()
    except InputError as e:
        return e


def _agree(what: str, fast: LegacyDocument | InputError, slow: LegacyDocument | InputError) -> None:
    """Both paths read the same document, or both refuse the file (messages may differ)."""
    if isinstance(fast, InputError) and isinstance(slow, InputError):
        return
    if isinstance(fast, InputError) or isinstance(slow, InputError):
        raise Finding(f"{what} and the tokenizer disagree: {fast!r} vs {slow!r}", "disagree")
    if fast != slow:
        raise Finding(
            f"{what} and the tokenizer read different documents:\n{fast}\n{slow}", "disagree"
        )


def check_xml(data: bytes, *, stream: bool = True) -> None:
    """``read_xml`` on both paths, and the fast paths agreeing with the tokenizer.

    "Agree": whenever a fast path decides (does not raise ``FastPathUnavailable``),
    its outcome equals the tokenizer's: an equal :class:`LegacyDocument` (same
    tables in the same order, same fields, same records, value by value;
    ``utf8`` takes no part in equality), or an ``InputError`` from both.

    ``stream``: also the import's streaming path (``FastPathScan`` fed in two
    chunks, then ``stream_tables`` over a file holding ``data``).
    """
    bounded("the XML readers", lambda: len(data), lambda: _check_xml(data, stream))


def _check_xml(data: bytes, stream: bool) -> None:
    slow = _outcome(lambda: reader.read_xml(data, fast=False))
    try:
        fast = _outcome(lambda: _read_lxml(data))
    except reader.FastPathUnavailable:
        pass
    else:
        _agree("the lxml fast path", fast, slow)
        _agree("read_xml(fast=True)", _outcome(lambda: reader.read_xml(data, fast=True)), slow)
    if stream:
        _check_stream(data, slow)


def _read_lxml(data: bytes) -> LegacyDocument:
    """The lxml fast path alone (``FastPathUnavailable`` when it cannot decide).

    Private, so its signature moves with the readers: with the limits in force
    when it takes them (issue 13's bounded readers), else bytes alone.
    """
    fast: Any = reader._read_lxml
    if len(inspect.signature(fast).parameters) == 1:
        return cast(LegacyDocument, fast(data))
    return cast(LegacyDocument, fast(data, None, getattr(reader, "resolve")(None)))  # noqa: B009


def _check_stream(data: bytes, slow: LegacyDocument | InputError) -> None:
    # A blocker split across two chunks must still be found.  (Chunks may block
    # more than the whole file does: a first chunk of 8 to ~14 bytes keeps the
    # declaration's "<?" for the next one; harmless, the tokenizer then decides.)
    scan = reader.FastPathScan()
    half = len(data) // 2
    scan.feed(data[:half])
    scan.feed(data[half:])
    whole = reader.FastPathScan()
    whole.feed(data)
    body = data[3:] if data.startswith(reader._BOM) else data
    blocked = reader._blocked(body)
    for how, s in (("in two chunks", scan), ("whole", whole)):
        if s.fast and blocked:
            raise Finding(f"FastPathScan ({how}) lets through a file _read_lxml blocks")
    if not whole.fast:
        return
    with open(_scratch(), "wb") as f:
        f.write(data)
    try:
        streamed = _outcome(
            lambda: LegacyDocument.from_tables(reader.stream_tables(_scratch()), utf8=True)
        )
    except reader.FastPathUnavailable:
        return
    _agree("the streaming fast path (stream_tables)", streamed, slow)


_SCRATCH: list[str] = []


def _scratch() -> str:
    """This process's one scratch file for ``stream_tables`` (removed at exit)."""
    if not _SCRATCH:
        fd, path = tempfile.mkstemp(prefix="rpdstore-fuzz-", suffix=".db", dir=_TMP)
        os.close(fd)
        atexit.register(os.unlink, path)
        _SCRATCH.append(path)
    return _SCRATCH[0]


# A RAM-backed folder where there is one: a temporary file per input.
_TMP = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None


# -- binary and gzip ----------------------------------------------------------------


def _inflated_size(data: bytes) -> int:
    """The input's size after decompression, as the bound counts it (gzip: best effort)."""
    if data[:2] != b"\x1f\x8b":
        return len(data)
    d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
    total, tail = 0, data
    try:
        while tail and not d.eof and total < 1 << 33:
            total += len(d.decompress(tail, 1 << 24))
            tail = d.unconsumed_tail
    except zlib.error:
        pass
    return max(total, len(data))


#: Zero-field tables let a few bytes claim millions of records (up to the reader's
#: cap); writing them back instrumented takes minutes, not what this harness is for.
_ROUND_TRIP_RECORDS = 100_000


def check_binary(data: bytes) -> None:
    """``files.decode`` (binary, gzip, and XML for whatever else) returns or raises
    InputError; a binary it reads survives ``write_binary`` -> ``read_binary`` unchanged."""
    sizes: list[int] = []

    def size() -> int:
        if not sizes:
            sizes.append(_inflated_size(data))
        return sizes[0]

    try:
        fmt, doc = bounded("decode", size, lambda: decode(data))
    except InputError:
        return
    if fmt == "xml" or sum(len(t.records) for t in doc.tables) > _ROUND_TRIP_RECORDS:
        return
    try:
        again = read_binary(write_binary(doc))
    except InputError as e:
        raise Finding(f"a document read from a {fmt} file cannot be written back: {e}") from e
    if again != doc:
        raise Finding(f"a {fmt} file's document changes through write_binary/read_binary")


# -- .ini settings text -------------------------------------------------------------


def settings_text(data: bytes) -> str:
    """The settings text a legacy file with these raw bytes gives (document strings)."""
    return data.decode("utf-8", "surrogateescape")


def check_ini(data: bytes) -> None:
    """``ini.entries`` never raises and its entries are consistent; ``set_ini_value``
    raises only EditError and gives a text in which MRPT reads the new value, with
    every other entry unchanged."""
    text = settings_text(data)
    found = bounded("ini.entries", lambda: len(data), lambda: ini.entries(text))
    slots = set()
    for e in found:
        if e.number != ini.number(e.value):
            raise Finding(
                f"entry {e.key!r}: number {e.number!r} but ini.number gives "
                f"{ini.number(e.value)!r} for {e.value!r}"
            )
        slot = (ini.fold(e.section), ini.fold(e.key))
        if slot in slots:
            raise Finding(f"key {e.key!r} of section {e.section!r} is listed twice")
        slots.add(slot)
    if found:
        e = found[len(data) % len(found)]  # one entry per input: lookup reads the whole text
        if e not in ini.lookup(text, e.key, e.section):
            raise Finding(f"lookup does not find entry {e!r}")
    # One edit per input (each reads the text twice), chosen by the input: the
    # existing key, a new key in its section, or a key in a new section.
    edits = [("fuzz_new_section", "fuzz_key")]
    if found:
        edits += [(e.section, e.key), (e.section, "fuzz_new_key")]
    section, key = edits[(data[-1] if data else 0) % len(edits)]
    _check_edit(text, found, section, key)


_NEW_VALUE = "fuzzed value 1"


def _check_edit(text: str, before: list[ini.Entry], section: str, key: str) -> None:
    try:
        edited = set_ini_value(text, section, key, _NEW_VALUE)
    except EditError:
        return
    want = (ini.fold(section), ini.fold(key))
    after = ini.entries(edited)
    hits = [e for e in after if (ini.fold(e.section), ini.fold(e.key)) == want]
    if [e.value for e in hits] != [_NEW_VALUE]:
        kind = _kind(text)
        tail = hits[0].value[len(_NEW_VALUE) :] if len(hits) == 1 else ""
        if hits[0:1] and hits[0].value.startswith(_NEW_VALUE) and tail.isspace():
            # _replace_value keeps a tail of \s (Unicode whitespace: \v \f \x1c-\x1f...)
            # where MRPT trims only spaces and tabs.
            kind = "edit-kept-space"
        raise Finding(f"set_ini_value({section!r}, {key!r}): MRPT reads {hits!r}", kind)

    def others(entries: list[ini.Entry]) -> list[tuple[str, str, str]]:
        return [
            (ini.fold(e.section), ini.fold(e.key), e.value)
            for e in entries
            if (ini.fold(e.section), ini.fold(e.key)) != want
        ]

    if others(after) != others(before):
        raise Finding(f"set_ini_value({section!r}, {key!r}) changed other entries", _kind(text))


def _kind(text: str) -> str:
    """The kind of a set_ini_value finding, for FUZZ_TOLERATE (each kind below was found
    and fixed once: rpdstore.ini_edit now reads every edit back)."""
    # MRPT reads nothing after a NUL, which a binary file's settings text can hold,
    # while set_ini_value edits the whole text.
    if "\0" in text:
        return "edit-nul"
    # A "[" line without "]" starts a section no read can name (rpdstore.ini), which
    # set_ini_value does not see: a key it adds after such a line is never read.
    if any(line.lstrip(" \t").startswith("[") and "]" not in line for line in _LINES.split(text)):
        return "edit-unclosed-header"
    # str.splitlines also ends lines at \v \f \x1c-\x1e \x85 \u2028 \u2029; MRPT only at CR, LF.
    if len(text.splitlines()) != len(_LINES.split(text.rstrip("\r\n"))):
        return "edit-splitlines"
    # A backslash ending the text (or before its last line end) joins nothing, until
    # a line is added after it.
    if text.endswith("\\") or text.rstrip("\r\n").endswith("\\"):
        return "edit-trailing-backslash"
    return "edit"


_LINES = re.compile(r"\r\n|\r|\n")


CHECKS: dict[str, Callable[[bytes], None]] = {
    "xml": check_xml,
    "binary": check_binary,
    "ini": check_ini,
}
