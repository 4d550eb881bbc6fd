"""Generated tables in the README and the docs: the stages' markdown outputs spliced between markers, never typed
by hand.

A block reads ``<!-- generated:data/eval/in_distribution.md -->`` ... ``<!-- /generated -->``; ``splice``
replaces what is between the markers by the named file's current text. ``README.md`` and every ``docs/*.md``
beside it are refreshed together (``make docs`` or ``reinvbc readme`` after ``dvc repro``): every source is read
before any file is written, so a missing one changes nothing.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

BLOCK = re.compile(r"(<!-- generated:(?P<src>[^ >]+) -->\n)(?P<body>.*?)(<!-- /generated -->)", re.S)
DOCS = "docs"  #: the folder beside README.md whose ``*.md`` files are refreshed with it


def splice(text: str, read: Callable[[str], str]) -> tuple[str, list[str]]:
    """``text`` with every generated block refreshed from ``read(source)``; returns it and the sources used."""
    used: list[str] = []

    def fill(m: re.Match) -> str:
        used.append(m["src"])
        return m.group(1) + read(m["src"]).rstrip("\n") + "\n" + m.group(4)

    return BLOCK.sub(fill, text), used


def documents(readme: str | Path = "README.md") -> list[Path]:
    """``readme`` and, for a ``README.md``, the ``docs/*.md`` beside it (sorted): the files refreshed together."""
    readme = Path(readme)
    docs = sorted((readme.parent / DOCS).glob("*.md")) if readme.name == "README.md" else []
    return [readme, *docs]


def refresh(files: list[Path], root: str | Path = ".") -> list[tuple[Path, str]]:
    """Refresh every generated block of ``files`` from the files under ``root``; the (document, source) pairs
    refreshed. Clear errors for a missing source (nothing written) and when no document has a block."""
    from pipeline.fileio import write_text

    root = Path(root)
    new: dict[Path, str] = {}
    done: list[tuple[Path, str]] = []
    for doc in files:

        def read(src: str, doc: Path = doc) -> str:
            path = root / src
            if not path.is_file():
                raise FileNotFoundError(f"{doc} shows {src}, which does not exist; run `dvc repro` first")
            return path.read_text()

        text, used = splice(doc.read_text(), read)
        if used:
            new[doc] = text
            done += [(doc, src) for src in used]
    if not done:
        raise ValueError(f"{', '.join(map(str, files))}: no <!-- generated:FILE --> blocks")
    for doc, text in new.items():
        if text != doc.read_text():
            write_text(doc, text)
    return done


def update_readme(readme: str | Path = "README.md", root: str | Path = ".") -> list[str]:
    """Refresh ``readme`` (a ``README.md``: with the ``docs/*.md`` beside it) in place, atomically, from the files
    under ``root``; the sources used, in order."""
    return [src for _, src in refresh(documents(readme), root)]
