"""The reader process of a bulk import: ``python -m rpdstore._reader``.

It answers requests on stdin with results on stdout, both pickled, one at a
time and in order: a request is ``(path, force, previous checksum)``, a result
what :func:`rpdstore.bulk.read_one` returns, or ``("bug", traceback)`` when
reading raised something that is not an rpdstore error.  A plain subprocess
rather than :mod:`multiprocessing`: a spawned multiprocessing child re-imports
the caller's ``__main__``, which runs any script without a ``__main__`` guard
a second time.
"""

from __future__ import annotations

import pickle
import signal
import sys
import traceback


def main() -> None:
    # Ctrl-C goes to the whole process group: the importing process handles it
    # (and closes our stdin, which ends us); a traceback from here would only
    # clutter the terminal.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from rpdstore.bulk import read_one

    requests, results = sys.stdin.buffer, sys.stdout.buffer
    while True:
        try:
            path, force, previous = pickle.load(requests)
        except EOFError:
            return
        try:
            answer: object = read_one(path, force, previous)
        except Exception:
            answer = ("bug", traceback.format_exc())
        pickle.dump(answer, results, protocol=pickle.HIGHEST_PROTOCOL)
        results.flush()


if __name__ == "__main__":
    main()
