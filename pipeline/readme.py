"""Generated README tables: the stages' markdown outputs spliced between markers, never typed by hand.

A block in the README reads ``<!-- generated:data/eval/in_distribution.md -->`` ... ``<!-- /generated -->``;
``splice`` replaces what is between the markers by the named file's current text (``reinvbc readme``,
``make readme`` after ``dvc repro``).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

BLOCK = re.compile(r"(<!-- generated:(?P<src>[^ >]+) -->\n)(?P<body>.*?)(<!-- /generated -->)", re.S)


def splice(text: str, read: Callable[[str], str]) -> tuple[str, list[str]]:
    """``text`` with every generated block refreshed from ``read(source)``; returns it and the sources used."""
    used: list[str] = []

    def fill(m: re.Match) -> str:
        used.append(m["src"])
        return m.group(1) + read(m["src"]).rstrip("\n") + "\n" + m.group(4)

    return BLOCK.sub(fill, text), used


def update_readme(readme: str | Path = "README.md", root: str | Path = ".") -> list[str]:
    """Refresh ``readme`` in place (atomically) from the files under ``root``; clear errors for missing ones."""
    from pipeline.fileio import write_text

    readme, root = Path(readme), Path(root)

    def read(src: str) -> str:
        path = root / src
        if not path.is_file():
            raise FileNotFoundError(f"{readme} shows {src}, which does not exist; run `dvc repro` first")
        return path.read_text()

    text, used = splice(readme.read_text(), read)
    if not used:
        raise ValueError(f"{readme} has no <!-- generated:FILE --> blocks")
    write_text(readme, text)
    return used
