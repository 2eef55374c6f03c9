"""Small helpers shared by the benchmarks: stage timing and memory readings."""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any


def rss_mb() -> tuple[float, float]:
    """(current RSS, high-water RSS) of this process in MB, from /proc (Linux)."""
    values: dict[str, float] = {}
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = int(value.split()[0]) / 1024
    return values.get("VmRSS", 0.0), values.get("VmHWM", 0.0)


@dataclass
class Stages:
    """Seconds spent in, and RSS (current, high-water MB) after, each instrumented call."""

    seconds: dict[str, float] = field(default_factory=dict)
    rss: dict[str, tuple[float, float]] = field(default_factory=dict)

    def add(self, name: str, secs: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + secs
        self.rss[name] = rss_mb()


@contextmanager
def instrumented(module: ModuleType, names: Sequence[str]) -> Iterator[Stages]:
    """Time the functions ``module.<name>`` while the block runs.

    The library's own entry point (say ``pipeline.import_file``) then runs
    unchanged, and the breakdown always shows the calls it really makes,
    whatever they are.  Names the module does not have are skipped; the
    originals are put back afterwards.
    """
    stages = Stages()
    saved: dict[str, Callable[..., Any]] = {}
    for name in names:
        fn = getattr(module, name, None)
        if not callable(fn):
            continue
        saved[name] = fn

        def wrapper(
            *args: Any, _fn: Callable[..., Any] = fn, _name: str = name, **kwargs: Any
        ) -> Any:
            t = time.perf_counter()
            try:
                return _fn(*args, **kwargs)
            finally:
                stages.add(_name, time.perf_counter() - t)

        setattr(module, name, functools.wraps(fn)(wrapper))
    try:
        yield stages
    finally:
        for name, fn in saved.items():
            setattr(module, name, fn)
