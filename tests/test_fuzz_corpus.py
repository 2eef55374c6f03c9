"""Replay the fuzzers' seeds and every saved crash input through their checks.

fuzz/checks.py holds what each atheris harness asserts about one input (return
or InputError, never another exception; memory within 300 MB + 3 x size; the
lxml fast paths agreeing with the tokenizer; ...).  It does not import atheris,
so this module runs everywhere; see fuzz/README.md for the fuzzing itself.
"""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

FUZZ = Path(__file__).resolve().parent.parent / "fuzz"
HARNESSES = ("xml", "binary", "ini")

#: Saved crash inputs whose bug is known and not fixed yet: "harness/file" -> why.
KNOWN: dict[str, str] = {
    "ini/edit-after-nul": (
        "set_ini_value edits the whole text while MRPT reads a settings text only up to its "
        "first NUL (which a binary file can carry): a new key is appended after it, unread"
    ),
    "ini/edit-removes-nul": (
        "set_ini_value replaces a value that holds a NUL, NUL included: the text after it, "
        "hidden from MRPT until then, becomes entries (j=1 here)"
    ),
    "ini/edit-after-unclosed-header": (
        "set_ini_value does not see a '[' line without ']' (which starts a section no read "
        "can name): a key added to the section before it lands after it, unread"
    ),
    "ini/edit-after-bare-bracket": (
        "set_ini_value appends a key after a '[' alone on the last line, which then names "
        "the section (SimpleIni reads the name on the next line): the key is never read"
    ),
    "ini/edit-keeps-control-space": (
        "set_ini_value keeps what follows the old value when it matches \\s (Unicode "
        "whitespace: \\v, \\f, \\x1c-\\x1f), which MRPT does not trim: 'new\\x1f' is read"
    ),
    "ini/edit-after-backslash-newline": (
        "the last line ends in a backslash and a line end (joining the empty rest); "
        "set_ini_value appends [fuzz_new_section] there, which the backslash joins to 'x'"
    ),
    "ini/edit-splitlines-formfeed": (
        "set_ini_value splits lines with str.splitlines (\\f, \\v, \\x1c-\\x1e, \\x85, "
        "\\u2028 end lines there, not for MRPT): ';\\f[s]' gets a line end after the \\f, "
        "[s] becomes a header and b moves into section s"
    ),
    "ini/edit-after-trailing-backslash": (
        "the text ends in a backslash (joining nothing); set_ini_value appends a line end and "
        "the new key, which the backslash then joins to the last line: key 'bfuzz_new_key'"
    ),
}


def _load(name: str) -> ModuleType:
    """fuzz/<name>.py as a module (fuzz/ is no package; works under --import-mode=importlib)."""
    full = f"rpdstore_fuzz_{name}"
    if full in sys.modules:
        return sys.modules[full]
    spec = importlib.util.spec_from_file_location(full, FUZZ / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[full] = module
    spec.loader.exec_module(module)
    return module


checks = _load("checks")
seeds = _load("seeds")


def _crash_cases() -> list[object]:
    cases: list[object] = []
    for harness in HARNESSES:
        folder = FUZZ / "crashes" / harness
        for p in sorted(folder.iterdir()) if folder.is_dir() else []:
            if p.name.startswith("."):
                continue
            key = f"{harness}/{p.name}"
            marks = [pytest.mark.xfail(reason=KNOWN[key], strict=False)] if key in KNOWN else []
            cases.append(pytest.param(harness, p, id=key, marks=marks))
    return cases


@pytest.mark.parametrize(("harness", "path"), _crash_cases())
def test_crash_input(harness: str, path: Path) -> None:
    check: Callable[[bytes], None] = checks.CHECKS[harness]
    check(path.read_bytes())


def test_every_known_crash_is_saved() -> None:
    for key in KNOWN:
        assert (FUZZ / "crashes" / key).is_file(), key


#: Seeds replayed per harness: an even sample (by content hash) keeps the module
#: under a second or two; every fuzz run replays all of them first anyway.
SEED_SAMPLE = 300


@pytest.fixture(scope="module")
def seed_inputs() -> dict[str, list[bytes]]:
    found: dict[str, set[bytes]] = seeds.seeds(seeds.DEFAULT_MAX_LEN)
    out = {}
    for harness, inputs in found.items():
        ordered = sorted(inputs, key=lambda b: hashlib.sha1(b).digest())
        step = max(1, len(ordered) // SEED_SAMPLE)
        out[harness] = ordered[::step]
    return out


@pytest.mark.parametrize("harness", HARNESSES)
def test_seeds(harness: str, seed_inputs: dict[str, list[bytes]]) -> None:
    """Seeds pass their harness's checks (a seed that fails is a finding too)."""
    check: Callable[[bytes], None] = checks.CHECKS[harness]
    assert seed_inputs[harness]
    failed = []
    for data in seed_inputs[harness]:
        try:
            check(data)
        except checks.Finding as e:
            failed.append(f"{data[:80]!r}...: {e}")
    assert not failed, "\n".join(failed)


def test_memory_check_measures() -> None:
    """The bound is really checked here (Linux): a call growing past it is a finding."""
    if not checks._PEAK.works:
        pytest.skip("no /proc/self/clear_refs: the peak cannot be measured")
    mb = checks.MB
    with pytest.raises(checks.Finding, match="over the bound"):
        checks.bounded("40 MB", lambda: 0, lambda: _touch(40 * mb), bound=lambda n: 20 * mb + n)
    checks.bounded("4 MB", lambda: 0, lambda: _touch(4 * mb), bound=lambda n: 20 * mb + n)


def _touch(n: int) -> None:
    b = bytearray(n)  # calloc'd: pages count in RSS only once written
    for i in range(0, n, 4096):
        b[i] = 1
