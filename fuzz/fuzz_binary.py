#!/usr/bin/env python3
"""Fuzz ``files.decode``: the binary reader and the gzip container.

    python fuzz/fuzz_binary.py -atheris_runs=1000001 -max_len=4096 fuzz/corpus/binary

What it checks: checks.check_binary (see fuzz/README.md).
"""

from harness import run

if __name__ == "__main__":
    run("binary", ["rpdstore.importers.csimpledb"])
