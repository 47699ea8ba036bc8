"""Generated sections of a hand-written markdown page, between two marker comments:

    <!-- bench:sim_throughput -->
    ... written by a script: the next run replaces it ...
    <!-- /bench:sim_throughput -->

A section is replaced, never appended to, so a page shows the latest run only; the text outside
the markers and the other sections stay byte for byte. A page without the section gets it at
the end (a page that does not exist yet is created). The benchmarks (bench/report.py) and
`paper_tables --page` write their figures into docs/benchmarks.md and RESULTS.md this way.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

_KEY = re.compile(r"[a-z0-9_]+(:[a-z0-9_]+)*")


def begin_marker(key: str) -> str:
    return f"<!-- {key} -->"


def end_marker(key: str) -> str:
    return f"<!-- /{key} -->"


def replace_section(page: str, key: str, body: str) -> str:
    """`page` with the section `key` holding `body`: replaced where it is, else appended."""
    if not _KEY.fullmatch(key):
        raise ValueError(f"bad section name {key!r}: use a-z, 0-9 and _")
    begin, end = begin_marker(key), end_marker(key)
    body = body.strip("\n")
    block = f"{begin}\n\n{body}\n\n{end}"  # blank lines: a table ends before the marker
    count = page.count(begin)
    if count == 0:
        if end in page:
            raise ValueError(f"{end} without {begin}")
        trailing = len(page) - len(page.rstrip("\n"))
        gap = "\n" * max(0, 2 - trailing) if page else ""  # one blank line before the block
        return f"{page}{gap}{block}\n"
    if count > 1:
        raise ValueError(f"{begin} appears {count} times")
    start = page.index(begin)
    stop = page.find(end, start)
    if stop < 0:
        raise ValueError(f"{begin} without {end}")
    return page[:start] + block + page[stop + len(end) :]


def write_section(path: Path, key: str, body: str) -> None:
    """Rewrite the section `key` of the page at `path` (atomically: a reader never sees half)."""
    page = path.read_text() if path.exists() else ""
    text = replace_section(page, key, body)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
