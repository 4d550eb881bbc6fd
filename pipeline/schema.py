"""Typed checks of configuration values: mapping values checked against a dataclass's type hints and the range
each field declares with :func:`param`, one line per problem (files are read by :mod:`pipeline.yamlfile`).

A field declares its range next to its default::

    epochs: int = param(30, ge=1)
    dropout: float = param(0.1, ge=0.0, lt=1.0)
    fc: tuple[int, ...] = param((128, 128), ge=1, min_len=1)       # a range applies to each element of a list
    pre_roll_s: tuple[float, float] = param((0.8, 1.2), ge=0.0, ordered="<=")   # [low, high]
    device: str = param("auto", pattern=DEVICE, describe="auto, cpu, cuda or cuda:N")

:func:`check` then accepts an ``int`` only as an int (not a bool, not 2.5, not "three"), a ``float`` as an int or a
finite float, a ``bool`` as true/false, a ``str`` as a string, a ``tuple[...]`` as a list of its element type and
``X | None`` as X or null, and explains each refusal: ``dynamics.batch = 0: must be an integer >= 1``.
"""

from __future__ import annotations

import difflib
import math
import re
import types
import typing
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field, fields
from datetime import date
from functools import cache
from typing import Any

RULE = "reinvbc.rule"  #: the dataclass field metadata key of a :class:`Rule`
DEVICE = r"auto|cpu|cuda(:\d+)?"  #: a torch device a stage may be told to use
DEVICES = "auto, cpu, cuda or cuda:N"  #: ``DEVICE`` in words
FOLDER_NAME = r"[^./\\][^/\\]*"  #: a folder name, not a path


@dataclass(frozen=True)
class Rule:
    """The values a field allows beyond its type (for a list: each element; ``ordered``: a ``[low, high]`` pair)."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[str, ...] | None = None
    pattern: str | None = None  #: a regular expression the whole string matches ...
    describe: str = ""  #: ... in words
    min_len: int = 0  #: lists: fewest elements
    ordered: str = ""  #: pairs: ``"<="`` (low <= high) or ``"<"`` (low < high)


def param(default: Any, **rule: Any) -> Any:
    """A dataclass field with ``default`` and the :class:`Rule` of ``rule``."""
    return field(default=default, metadata={RULE: Rule(**rule)})


class ConfigError(ValueError):
    """Problems in one configuration file: each one line, ``SOURCE: KEY.PATH = VALUE: must be ...``."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source, self.raw = source, list(problems)  #: the problems without the source
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


def unknown_keys(given: Collection[Any], known: Collection[str], where: str) -> list[str]:
    """One problem per key of ``given`` not in ``known``, with the closest known key and all of them."""
    out = []
    for key in sorted(set(map(str, given)) - set(known)):
        close = difflib.get_close_matches(key, list(known), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]}?)" if close else ""
        out.append(f"{where + '.' if where else ''}{key}: unknown key{hint}; {where or 'top-level'} keys: "
                   f"{', '.join(sorted(known))}")
    return out


def values_of(doc: Mapping[str, Any], key: str, prefix: str = "") -> tuple[dict[str, Any], list[str]]:
    """A copy of the mapping ``doc[key]`` (empty when absent or null), and a problem when it is not a mapping."""
    sec = doc.get(key)
    if sec is None:
        return {}, []
    if not isinstance(sec, dict):
        return {}, [f"{prefix}{key} = {show(sec)}: must be a mapping of its keys"]
    return dict(sec), []


def split(sec: Mapping[str, Any], where: str, parts: list[tuple[type, tuple[str, ...]]],
          names: Mapping[str, str] | None = None, extra: tuple[str, ...] = ()) -> tuple[list[dict], list[str]]:
    """The keys of one section shared out to the dataclasses of ``parts`` (each with the fields it does not take
    from the file) and :func:`check`-ed: their constructor arguments, and the problems, unknown keys (``extra``:
    keys read elsewhere) included."""
    names = names or {}
    keys_of = [[f.name for f in fields(cls) if f.name not in skip] for cls, skip in parts]
    problems = unknown_keys(sec, {names.get(k, k) for ks in keys_of for k in ks} | set(extra), where)
    out = []
    for (cls, _), keys in zip(parts, keys_of, strict=True):
        kwargs, errs = check(cls, {k: sec[names.get(k, k)] for k in keys if names.get(k, k) in sec}, where, names)
        out.append(kwargs)
        problems += errs
    return out, problems


def check(cls: type, values: Mapping[str, Any], where: str, names: Mapping[str, str] | None = None
          ) -> tuple[dict[str, Any], list[str]]:
    """``values`` (fields of dataclass ``cls``) as constructor arguments (lists as tuples, ints of float fields as
    floats) and one problem per value its type hint or :class:`Rule` refuses. ``names`` maps a field to the key
    the file uses for it (in the messages ``WHERE.KEY``)."""
    hints, rules = _schema(cls)
    kwargs, problems = {}, []
    for name, value in values.items():
        expect = refuse(value, hints[name], rules.get(name, Rule()))
        if expect:
            problems.append(f"{where}.{(names or {}).get(name, name)} = {show(value)}: must be {expect}")
        else:
            kwargs[name] = _convert(value, hints[name])
    return kwargs, problems


def refuse(value: Any, hint: Any, rule: Rule) -> str | None:
    """``None`` when ``value`` is a ``hint`` within ``rule``, else what it must be (``an integer >= 1``)."""
    args = typing.get_args(hint)
    if _is_union(hint):
        inner = [a for a in args if a is not type(None)]
        if value is None and len(inner) < len(args):
            return None
        whys = [refuse(value, a, rule) for a in inner]
        return None if None in whys else " or ".join(whys) + (" or null" if len(inner) < len(args) else "")
    if typing.get_origin(hint) is tuple:
        return _refuse_list(value, args, rule)
    if not _is_type(value, hint) or (isinstance(value, str) and not _str_ok(value, rule)) \
            or (isinstance(value, int | float) and not _in_range(value, rule)):
        return _describe(hint, rule)
    return None


def _refuse_list(value: Any, args: tuple, rule: Rule) -> str | None:
    """What a tuple field (a YAML list) ``value`` must be, or ``None``."""
    variadic = len(args) == 2 and args[1] is Ellipsis
    elem = args[0] if args else Any
    what = _list_words(args, rule)
    if not isinstance(value, list | tuple):
        single = refuse(value, elem, rule) is None and variadic
        return f"{what}, e.g. [{show(value)}]" if single else what
    if (not variadic and len(value) != len(args)) or len(value) < rule.min_len \
            or any(refuse(v, elem, rule) for v in value):
        return what
    if rule.ordered and len(value) == 2 and not (value[0] < value[1] if rule.ordered == "<" else value[0] <= value[1]):
        return what
    return None


def _list_words(args: tuple, rule: Rule) -> str:
    """``a list of integers >= 1`` / ``a list [low, high] of numbers >= 0 with low <= high``."""
    variadic = len(args) == 2 and args[1] is Ellipsis
    elems = _describe(args[0] if args else Any, rule, plural=True)
    if not variadic and rule.ordered and len(args) == 2:
        return f"a list [low, high] of {elems} with low {rule.ordered} high"
    if not variadic:
        return f"a list of {len(args)} {elems}"
    return f"a list of {'one or more ' if rule.min_len == 1 else ''}{elems}"


def _is_union(hint: Any) -> bool:
    return typing.get_origin(hint) in (typing.Union, types.UnionType)


def _is_type(value: Any, hint: Any) -> bool:
    """``value`` is of the plain type ``hint`` (a bool is no number, an int is a float, a float must be finite)."""
    if hint is Any:
        return True
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint) if isinstance(hint, type) else True


def _str_ok(value: str, rule: Rule) -> bool:
    if rule.choices is not None and value not in rule.choices:
        return False
    return rule.pattern is None or re.fullmatch(rule.pattern, value) is not None


def _in_range(x: float, rule: Rule) -> bool:
    return not ((rule.ge is not None and not x >= rule.ge) or (rule.gt is not None and not x > rule.gt)
                or (rule.le is not None and not x <= rule.le) or (rule.lt is not None and not x < rule.lt))


_WORDS = {int: ("an integer", "integers"), float: ("a number", "numbers"), bool: ("true or false", "true/false"),
          str: ("a string", "strings")}


def _describe(hint: Any, rule: Rule, plural: bool = False) -> str:
    """What a value of ``hint`` within ``rule`` is, in words (``a number in [0, 1)``)."""
    if rule.choices is not None or rule.pattern is not None:
        one = f"one of {', '.join(rule.choices)}" if rule.choices is not None else \
            rule.describe or f"a string matching {rule.pattern}"
        return f"strings, each {one}" if plural else one
    words = _WORDS.get(hint, ("a value", "values"))[plural]
    return f"{words}{_range_words(rule)}"


def _range_words(rule: Rule) -> str:
    lo, lo_b = (rule.ge, "[") if rule.ge is not None else (rule.gt, "(")
    hi, hi_b = (rule.le, "]") if rule.le is not None else (rule.lt, ")")
    if lo is not None and hi is not None:
        return f" in {lo_b}{lo:g}, {hi:g}{hi_b}"
    if lo is not None:
        return f" {'>=' if lo_b == '[' else '>'} {lo:g}"
    if hi is not None:
        return f" {'<=' if hi_b == ']' else '<'} {hi:g}"
    return ""


def _convert(value: Any, hint: Any) -> Any:
    """A checked value as the field holds it: lists as tuples, ints of float fields as floats."""
    if _is_union(hint):
        fits = [a for a in typing.get_args(hint) if a is not type(None) and refuse(value, a, Rule()) is None]
        return _convert(value, fits[0]) if value is not None and fits else value
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        elems = [args[0] if len(args) == 2 and args[1] is Ellipsis else a for a in args] or [Any]
        return tuple(_convert(v, elems[min(i, len(elems) - 1)]) for i, v in enumerate(value))
    return float(value) if hint is float else value


def show(value: Any) -> str:
    """A value as a message quotes it, in YAML's words where they differ (``true``, ``null``; a date as its text)."""
    if isinstance(value, bool) or value is None:
        return {True: "true", False: "false", None: "null"}[value]
    return repr(value.isoformat()) if isinstance(value, date) else repr(value)


@cache
def _schema(cls: type) -> tuple[dict[str, Any], dict[str, Rule]]:
    """Field type hints and rules of dataclass ``cls``; a name only a type checker imports (``TYPE_CHECKING``)
    stands for ``Any`` (such fields are nested sections, built on their own)."""
    unresolved: dict[str, Any] = {}
    while True:
        try:
            hints = typing.get_type_hints(cls, localns=unresolved)
            break
        except NameError as exc:
            if not exc.name or exc.name in unresolved:
                raise
            unresolved[exc.name] = Any
    return hints, {f.name: f.metadata[RULE] for f in fields(cls) if RULE in f.metadata}
