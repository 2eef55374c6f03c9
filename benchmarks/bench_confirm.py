"""The editor's confirm page before a fleet-wide revert (issue 14 part 1), and the revert.

usage: bench_confirm.py [N ...]   (default: 500 5000)

For each N: a synthetic fleet of N robots (``fleet.py``) imported into a fresh
SQLite store as one changeset; then, over HTTP through the app (TestClient, no
network): ``GET /changesets/1/revert`` (the plan, its diff cut at 200 lines and
its summary by kind), its answer size, and the confirm ``POST`` that reverts
it (without following the redirect).  Prints the median of 3 page loads.
"""

from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path

from _timing import peak_rss
from fastapi.testclient import TestClient
from fleet import make_store

from rpdstore.server import asgi
from rpdstore.store import open_store

TOKEN = "b" * 43


def hidden(html: str) -> dict[str, str]:
    form = re.search(r'<form[^>]*id="confirm"[^>]*>(.*?)</form>', html, re.S)
    assert form, "no confirm form"
    return dict(re.findall(r'<input type="hidden" name="(\w+)" value="([^"]*)">', form.group(1)))


def measure(n: int, work: Path) -> None:
    db, xml = work / f"fleet{n}.sqlite", work / f"fleet{n}.xml"
    make_store(db, n, xml)
    with open_store(db) as store:
        app = asgi(store, "127.0.0.1", 8642, TOKEN)
        with TestClient(app, base_url="http://127.0.0.1:8642") as web:
            web.post("/login", data={"token": TOKEN})
            times = []
            with peak_rss() as page_peak:
                for _ in range(3):
                    t = time.perf_counter()
                    page = web.get("/changesets/1/revert")
                    times.append(time.perf_counter() - t)
            summary = re.search(r'id="summary">(.*?)</p>', page.text, re.S)
            with peak_rss() as write_peak:
                t = time.perf_counter()
                form = hidden(page.text)
                done = web.post("/changesets/1/revert", data=form, follow_redirects=False)
                write = time.perf_counter() - t
            assert done.status_code == 303 and store.robots() == []
    print(
        f"{n:>6} robots: confirm page {statistics.median(times) * 1000:7.0f} ms, "
        f"{len(page.content) / 1024:5.1f} KB, {page_peak}; confirm + revert "
        f"{write * 1000:7.0f} ms, {write_peak}"
    )
    print(f"        {summary.group(1) if summary else '?'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", type=int, nargs="*", default=[500, 5000])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.n:
            measure(n, Path(tmp))


if __name__ == "__main__":
    main()
