"""Small helpers shared by the benchmarks: stage timing and memory readings.

Peak RSS, as every benchmark prints it beside its times, is measured one of two ways:

* in the benchmark's process (:func:`peak_rss`): Linux's high-water mark
  (``VmHWM``) is reset to the current RSS before the call (``5`` written to
  ``/proc/self/clear_refs``), so each call's peak is its own even after a larger
  one (``ru_maxrss`` only ever grows); it includes what the process already holds
  (interpreter, modules, the benchmark's data), so it is printed with the part
  the call added: ``peak 85 MB (+40)``.  Where the reset is not allowed the
  peak is the process's so far, marked ``>=``;
* in a fresh process (:func:`child_run`): ``ru_maxrss`` of that one child from
  ``os.wait4`` (``RUSAGE_CHILDREN`` would be the largest of all children so far).
  This is what a command costs, and how the baseline and rpdstore are measured
  apart: each side in its own interpreter, importing only what it needs.
  A server's is read while it runs (:func:`peak_mb` of its pid).
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

#: This folder: children put it on ``sys.path`` to import the benchmarks' modules.
HERE = Path(__file__).resolve().parent


def rss_mb() -> tuple[float, float]:
    """(current RSS, high-water RSS) of this process in MB, from /proc (Linux)."""
    values: dict[str, float] = {}
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = int(value.split()[0]) / 1024
    return values.get("VmRSS", 0.0), values.get("VmHWM", 0.0)


def peak_mb(pid: int | str = "self") -> float:
    """High-water RSS of a live process (default this one) in MB, from /proc (Linux)."""
    with open(f"/proc/{pid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return 0.0


def tree_peak_mb(pid: int) -> float:
    """The high-water RSS of a live process and of all its descendants, summed (MB):
    a server with worker processes."""
    total = 0.0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            total += peak_mb(p)
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children", encoding="ascii") as f:
                    todo += [int(c) for c in f.read().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue  # gone meanwhile
    return total


def reset_peak() -> bool:
    """Reset this process's high-water RSS to its current RSS; False where not allowed."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
    except OSError:
        return False
    return True


@dataclass
class Peak:
    """Peak RSS (MB) during a :func:`peak_rss` block, and the RSS it started from."""

    start: float = 0.0
    peak: float = 0.0
    exact: bool = True  # False: the reset was refused; ``peak`` is the process's so far

    @property
    def added(self) -> float:
        return max(0.0, self.peak - self.start)

    def __str__(self) -> str:
        return f"peak {'' if self.exact else '>='}{self.peak:.0f} MB (+{self.added:.0f})"


@contextmanager
def peak_rss() -> Iterator[Peak]:
    """Measure the peak RSS of the block in this process (see the module doc)."""
    p = Peak()
    p.exact = reset_peak()
    p.start = rss_mb()[0]
    try:
        yield p
    finally:
        p.peak = peak_mb()


def measured(fn: Callable[[], Any]) -> tuple[float, Peak]:
    """Seconds and :class:`Peak` of one call of ``fn`` in this process."""
    with peak_rss() as p:
        t = time.perf_counter()
        fn()
        secs = time.perf_counter() - t
    return secs, p


@dataclass(frozen=True)
class ChildRun:
    """One fresh process: its wall seconds (start-up included) and peak RSS (MB)."""

    seconds: float
    peak: float
    returncode: int
    cpu: float = 0.0  # user + system seconds of that one child

    def __str__(self) -> str:
        return f"{self.seconds:6.2f} s  cpu {self.cpu:6.2f} s  peak {self.peak:5.0f} MB"


def child_run(cmd: Sequence[str], **popen: Any) -> ChildRun:
    """Run ``cmd`` to its end; its time and its peak RSS from ``os.wait4``.

    That ``ru_maxrss`` starts from this process's high-water mark at the fork
    (Linux carries it across ``execve``): a child smaller than this process
    reads as this process.  :func:`python_child` has the child report its own.
    """
    t = time.perf_counter()
    proc = subprocess.Popen(list(cmd), **popen)
    _pid, status, usage = os.wait4(proc.pid, 0)
    secs = time.perf_counter() - t
    proc.returncode = os.waitstatus_to_exitcode(status)
    cpu = usage.ru_utime + usage.ru_stime
    return ChildRun(secs, usage.ru_maxrss / 1024, proc.returncode, cpu)


#: Run by each :func:`python_child` at exit: its own high-water mark, to a file.
_REPORT_PEAK = """
import atexit as _atexit, os as _os
def _peak(path=_os.environ["RPD_BENCH_PEAK"]):
    with open("/proc/self/status") as src, open(path, "w") as dst:
        dst.write(src.read())
_atexit.register(_peak)
"""


def python_child(code: str, **popen: Any) -> ChildRun:
    """``python -c code`` (this folder on ``sys.path``) in a fresh process: its time, and
    the peak RSS it reports itself at exit (``VmHWM`` of its own image)."""
    prelude = f"import sys; sys.path.insert(0, {str(HERE)!r})\n{_REPORT_PEAK}\n"
    fd, report = tempfile.mkstemp(prefix="rpdbench-peak-")
    os.close(fd)
    env = dict(popen.pop("env", None) or os.environ, RPD_BENCH_PEAK=report)
    try:
        run = child_run([sys.executable, "-c", prelude + code], env=env, **popen)
        with open(report, encoding="ascii") as f:
            hwm = [line for line in f if line.startswith("VmHWM:")]
    finally:
        os.unlink(report)
    peak = int(hwm[0].split()[1]) / 1024 if hwm else run.peak
    return ChildRun(run.seconds, peak, run.returncode, run.cpu)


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
