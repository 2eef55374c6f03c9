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
KNOWN: dict[str, str] = {}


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
