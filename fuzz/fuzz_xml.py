#!/usr/bin/env python3
"""Fuzz ``read_xml`` (both paths) and the lxml fast paths against the tokenizer.

    python fuzz/fuzz_xml.py -atheris_runs=1000001 -max_len=4096 fuzz/corpus/xml

What it checks: checks.check_xml (see fuzz/README.md).
"""

from harness import run

if __name__ == "__main__":
    run(
        "xml",
        [
            "rpdstore.importers.csimpledb.reader",
            "rpdstore.importers.csimpledb.xmlparser",
            "rpdstore.importers.csimpledb.document",
        ],
    )
