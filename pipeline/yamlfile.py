"""Reading YAML configuration files (``params.yaml``, profiles, signal maps) safely, with one-line errors naming
the file and, for a syntax error or a key given twice, its line and column."""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Any

import yaml


class _UniqueKeyLoader(yaml.SafeLoader):
    """The safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, yaml.Mark] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (first on line {seen[key].line + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep)


def read_yaml(path: str | Path, what: str = "YAML file") -> Any:
    """The parsed YAML document at ``path`` (``None`` when empty); a missing file, bytes that are not UTF-8, a
    syntax error or a duplicated key give one line naming the file (and line:column where there is one)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    data = path.read_bytes()
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ValueError(f"{path}:{line}: not UTF-8 text (byte {exc.start}); a {what} is UTF-8 YAML") from exc
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # a SafeLoader
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = f":{mark.line + 1}:{mark.column + 1}" if mark else ""
        ctx, cm = exc.context, exc.context_mark
        where = f" ({ctx} at line {cm.line + 1}, column {cm.column + 1})" if ctx and cm and exc.problem else ""
        raise ValueError(f"{path}{at}: not valid YAML: {exc.problem or ctx}{where}") from exc
    except yaml.reader.ReaderError as exc:  # a control character
        line, ch = text.count("\n", 0, exc.position) + 1, exc.character
        what = f"U+{ch:04X}" if isinstance(ch, int) else repr(ch)
        raise ValueError(f"{path}:{line}: not valid YAML: character {what} is not allowed") from exc
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from exc
