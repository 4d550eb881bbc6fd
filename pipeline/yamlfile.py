"""Reading YAML configuration files (``params.yaml``, profiles, signal maps) safely, with one-line errors naming
the file and, for a syntax error or a key given twice, its line and column."""

from __future__ import annotations

import re
import typing
from pathlib import Path
from typing import Any

import yaml

MERGE = "tag:yaml.org,2002:merge"
#: YAML 1.2 floats (what DVC's parser reads): ``1e-4`` is a number, where PyYAML's YAML 1.1 reads it as a string
FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?$"
                   r"|^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$")


class _UniqueKeyLoader(yaml.SafeLoader):
    """The safe loader, refusing a key given twice in one mapping (PyYAML keeps the last one silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, yaml.Mark] = {}
        for key_node, _ in node.value:
            if key_node.tag == MERGE:  # ``<<: *base``: its keys come first, the mapping's own may override them
                continue
            key = self.construct_object(key_node, deep=deep)
            if isinstance(key, typing.Hashable) and key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (first on line {seen[key].line + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep)


_UniqueKeyLoader.yaml_implicit_resolvers = {k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
                                            for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_UniqueKeyLoader.add_implicit_resolver("tag:yaml.org,2002:float", FLOAT, list("-+0123456789."))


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
