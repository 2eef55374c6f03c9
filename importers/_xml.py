"""The one place an lxml parser is built (DESIGN.md §2).

Untrusted legacy files reach lxml only through :func:`safe_parser`: no entity
expansion, no DTD loading or validation, no network, no XInclude (never call
``.xinclude()``), and the declared encoding is overridden (MRPT ignores it).
lxml >= 6.2 is required: earlier releases let external entities through
``iterparse``.
"""

from __future__ import annotations

import os
from typing import Any

from lxml import etree

_SAFE: dict[str, Any] = {
    "encoding": "utf-8",  # MRPT never looks at encoding="…" (FORMAT.md §3.1)
    "resolve_entities": False,
    "load_dtd": False,
    "dtd_validation": False,
    "no_network": True,
    "huge_tree": False,
    "remove_blank_text": False,
    "remove_comments": False,
    "remove_pis": False,
    "strip_cdata": False,
}


def safe_iterparse(
    source: str | os.PathLike[str], *, tag: str
) -> etree.iterparse[tuple[str, etree._Element]]:
    """``etree.iterparse`` over a file with the same switches as :func:`safe_parser`."""
    return etree.iterparse(os.fspath(source), events=("end",), tag=tag, **_SAFE)


def safe_parser() -> etree.XMLParser:
    """A fresh parser that cannot be made to fetch, expand or load anything."""
    return etree.XMLParser(collect_ids=False, **_SAFE)
