#!/usr/bin/env python3
"""Fuzz ``rpdstore.ini`` (settings text to entries) and ``edit.set_ini_value``.

    python fuzz/fuzz_ini.py -atheris_runs=1000001 -max_len=4096 fuzz/corpus/ini

What it checks: checks.check_ini (see fuzz/README.md).
"""

from harness import run

if __name__ == "__main__":
    run("ini", ["rpdstore.ini", "rpdstore.edit"])
