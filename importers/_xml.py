"""The one place an lxml parser is built (DESIGN.md §2).

Untrusted legacy files reach lxml only through :func:`safe_parser`: no entity
expansion, no DTD loading or validation, no network, no XInclude (never call
``.xinclude()``), and the declared encoding is overridden (MRPT ignores it).
lxml >= 6.2 is required: earlier releases let external entities through
``iterparse``.

``huge=True`` lifts libxml2's 10 MB limit on one text, attribute or comment
(and 50,000 bytes on a name) for a file that needs it: the reader's own
``ReadLimits.max_value`` bounds them instead.  It also raises libxml2's depth
limit from 256 to 2048 levels: still bounded, and a caller that wants the default
depth (the XML reader does, so that both parsers take the same files) counts
levels itself from the ``start`` events it then gets.  Entities, DTDs and the
network stay off either way.
"""

from __future__ import annotations

import os
from typing import IO, Any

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


#: The most levels of elements libxml2 takes without ``huge``.
DEFAULT_DEPTH = 256


def safe_iterparse(
    source: str | os.PathLike[str] | IO[bytes], *, tag: str, huge: bool = False
) -> etree.iterparse[tuple[str, etree._Element]]:
    """``etree.iterparse`` over a file with the same switches as :func:`safe_parser`.

    ``huge``: see the module doc; the events are then ``start`` and ``end`` of
    every element (``tag`` unfiltered), for the caller to count levels.
    """
    src = source if not isinstance(source, (str, os.PathLike)) else os.fspath(source)
    if huge:
        return etree.iterparse(src, events=("start", "end"), **{**_SAFE, "huge_tree": True})
    return etree.iterparse(src, events=("end",), tag=tag, **_SAFE)


def safe_parser() -> etree.XMLParser:
    """A fresh parser that cannot be made to fetch, expand or load anything."""
    return etree.XMLParser(collect_ids=False, **_SAFE)
