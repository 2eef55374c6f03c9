"""The atheris driver the three ``fuzz_*.py`` harnesses share.

``FUZZ_TOLERATE=kind,kind`` lets a long run go on past known findings of those
kinds (:class:`checks.Finding` ``kind``), printing the first of each kind once.

Only rpdstore's own modules under test are instrumented for coverage (lxml and
zlib are C and never are): those named by the harness.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(harness: str, instrument: Sequence[str]) -> None:
    import atheris  # type: ignore[import-untyped]

    sys.path.insert(0, str(HERE))
    with atheris.instrument_imports(include=list(instrument)):
        import checks  # the rpdstore modules it imports get instrumented

    check = checks.CHECKS[harness]
    tolerate = {k for k in os.environ.get("FUZZ_TOLERATE", "").split(",") if k}
    seen: set[str] = set()

    def one_input(data: bytes) -> None:
        try:
            check(data)
        except checks.Finding as e:
            if e.kind not in tolerate:
                raise
            if e.kind not in seen:
                seen.add(e.kind)
                print(f"tolerated known finding {e.kind}: {data!r}: {e}", file=sys.stderr)

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()
