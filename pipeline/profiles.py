"""Parameter profiles: ``profiles/<name>.yaml`` overlays of the ``params.yaml`` keys they change, put in force for
one run and taken back after it.

``reinvbc params --profile NAME`` prints the merged parameters (``--write PATH`` writes them elsewhere);
``default`` is ``params.yaml`` as it is. A profile is validated merged over the base
(:func:`pipeline.config.check_params`), its problems named after the profile's file; ``reinvbc params --check``
checks the base and every profile.

DVC reads ``params.yaml`` only, so a profile in force *is* a rewritten ``params.yaml``. :func:`use_profile` keeps
the user's own file (comments and all, byte for byte) in the gitignored ``.reinvbc/params.yaml`` first and
records what it wrote in ``.reinvbc/profile.json``; :func:`restore_default` puts the saved bytes back, and refuses
(nothing changed) when ``params.yaml`` was edited while the profile was in force, so no edit is lost silently.
``make repro PROFILE=NAME`` applies NAME, runs ``dvc repro`` and restores on its way out, and every ``make repro``
first restores a profile a killed run left in force: a profile never outlives the run it was asked for.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from pathlib import Path

import yaml

from pipeline.config import check_params, load_params
from pipeline.fileio import atomic_path, write_json
from pipeline.schema import show
from pipeline.yamlfile import read_yaml

PROFILES_DIR = "profiles"
STATE_DIR = ".reinvbc"  #: beside params.yaml, gitignored: the user's own params.yaml while a profile is in force
SAVED = "params.yaml"  #: the saved file's name in STATE_DIR
EDITED = "params.edited.yaml"  #: an edited params.yaml kept by a forced restore
STATE = "profile.json"  #: what is in force: profile, the SHA-256 of the file written and of the one saved
#: first line of a file written for a profile (``--use``'s, or ``--write``'s of earlier versions)
MARK = re.compile(r"^# (?:Profile '(?P<a>[^']+)' in force|params\.yaml for profile '(?P<b>[^']+)')")


class ProfileError(ValueError):
    """A profile cannot be put in force or taken back without losing the user's edits (one line, what to do)."""


def deep_merge(base: dict, overlay: dict) -> dict:
    """``overlay`` merged into a copy of ``base`` (nested mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, val in overlay.items():
        out[key] = deep_merge(out[key], val) if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def profile_names(root: str | Path = ".") -> list[str]:
    """The profiles of ``root/profiles`` (``default`` first: the base file as it is)."""
    return ["default", *sorted(p.stem for p in (Path(root) / PROFILES_DIR).glob("*.yaml"))]


def apply_profile(params: dict, profile: str, root: str | Path = ".") -> dict:
    """Parameters with a profile overlay applied (``default`` is the file as it is), validated."""
    if profile == "default":
        return params
    path = Path(root) / PROFILES_DIR / f"{profile}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"unknown profile {profile!r}; known: {', '.join(profile_names(root))}")
    overlay = read_yaml(path, "profile")
    if overlay is not None and not isinstance(overlay, dict):
        raise ValueError(f"{path}: a profile is a mapping of stage sections, got {show(overlay)}")
    merged = deep_merge(params, overlay or {})
    check_params(merged, str(path))
    return merged


def check_all(base: str | Path = "params.yaml", root: str | Path = ".") -> list[str]:
    """Validate ``base`` and every profile over it; the files checked, or one error listing every problem."""
    params = load_params(base)
    problems, checked = [], [str(base)]
    for name in profile_names(root)[1:]:
        try:
            apply_profile(params, name, root)
        except ValueError as exc:  # its YAML, or values (ConfigError: one line each)
            problems.append(str(exc))
        checked.append(str(Path(root) / PROFILES_DIR / f"{name}.yaml"))
    if problems:
        raise ValueError("\n".join(problems))
    return checked


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _write_bytes(path: Path, data: bytes) -> None:
    """``data`` at ``path`` atomically (temp + rename), byte for byte."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _state(params: Path) -> dict | None:
    """The profile in force over ``params`` (``.reinvbc/profile.json``), or None."""
    path = params.parent / STATE_DIR / STATE
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
        return state if {"profile", "written_sha256", "saved_sha256"} <= set(state) else None
    except (ValueError, UnicodeDecodeError):
        return None


def _marked(data: bytes) -> str | None:
    """The profile a file says (on its first line) it was written for, or None."""
    m = MARK.match(data.split(b"\n", 1)[0].decode("utf-8", "replace"))
    return (m["a"] or m["b"]) if m else None


def active_profile(params: str | Path = "params.yaml") -> str:
    """The profile ``params`` holds now: the one put in force by :func:`use_profile`, the one its first line names
    (a file written by ``--write``), else ``default``."""
    params = Path(params)
    state = _state(params)
    if state:
        return state["profile"]
    return (_marked(params.read_bytes()) if params.is_file() else None) or "default"


def header(profile: str, params: Path) -> str:
    """The comment that opens a ``params.yaml`` written for ``profile``: what it is and how it goes back."""
    saved = params.parent / STATE_DIR / SAVED
    return (f"# Profile '{profile}' in force: {PROFILES_DIR}/{profile}.yaml over your params.yaml "
            f"(`reinvbc params --use {profile}`).\n# Your own file is kept byte for byte in {saved}; "
            "`reinvbc params --use default`\n# (or any `make repro`) puts it back. Do not edit this one: an edited "
            "file is not replaced.\n")


def _ours(params: Path, state: dict, force: bool = False) -> tuple[bytes, bytes]:
    """The saved original and the current bytes of ``params`` while ``state`` is in force; refuses a damaged
    saved copy, and (unless ``force``) a ``params`` edited since the profile wrote it."""
    folder = params.parent / STATE_DIR
    saved = folder / SAVED
    if not saved.is_file() or _sha(original := saved.read_bytes()) != state["saved_sha256"]:
        raise ProfileError(f"profile {state['profile']!r} is in force but {saved}, your own {params}, is missing "
                           f"or changed: `git checkout {params}` brings back the committed one, then delete {folder}")
    current = params.read_bytes() if params.is_file() else b""
    if not force and current != original and _sha(current) != state["written_sha256"]:
        raise ProfileError(f"{params} was edited while profile {state['profile']!r} was in force: not restored, "
                           f"nothing changed. Your own file is {saved}; copy what you need from the edited one, "
                           f"then `reinvbc params --use default --force` (the edited file is kept as "
                           f"{folder / EDITED})")
    return original, current


def restore_default(params: str | Path = "params.yaml", force: bool = False) -> str:
    """Put the user's own ``params`` back if a profile is in force; what was done, one line. Refuses
    (:class:`ProfileError`, nothing changed) when ``params`` was edited while the profile was in force (``force``:
    restore anyway, the edited file kept as ``.reinvbc/params.edited.yaml``), or when it was written for a profile
    with no saved original (``reinvbc params --write params.yaml`` by hand)."""
    params = Path(params)
    state, folder = _state(params), params.parent / STATE_DIR
    if state is None:
        name = _marked(params.read_bytes()) if params.is_file() else None
        if name:
            raise ProfileError(f"{params} was written for profile {name!r} (its first line says so) and no original "
                               f"is saved in {folder}: `git checkout {params}` brings back the committed one (or "
                               "delete that first line to keep it as your default)")
        return f"profile default: {params} is your own"
    original, current = _ours(params, state, force)
    if current not in (original, b"") and _sha(current) != state["written_sha256"]:  # forced: keep the edits
        _write_bytes(folder / EDITED, current)
    if current != original:
        _write_bytes(params, original)
    (folder / STATE).unlink()
    (folder / SAVED).unlink()
    return f"profile {state['profile']!r} taken back: {params} is your own again, byte for byte"


def use_profile(profile: str, params: str | Path = "params.yaml", root: str | Path = ".") -> str:
    """Put ``profile`` in force: ``params`` rewritten as ``root/profiles/<profile>.yaml`` over the user's own file,
    which is saved first (once: a second profile replaces the first, never stacks on it). ``default`` restores
    (:func:`restore_default`). What was done, one line; a bad profile changes nothing."""
    if profile == "default":
        return restore_default(params)
    params = Path(params)
    state, folder = _state(params), params.parent / STATE_DIR
    if state is not None:  # a profile in force: the base is the saved original, and params.yaml must be ours
        base, _ = _ours(params, state)
    else:
        base = params.read_bytes()
        if name := _marked(base):
            raise ProfileError(f"{params} was written for profile {name!r} (its first line says so), not your own "
                               f"parameters: `git checkout {params}` brings back the committed one first")
    merged = apply_profile(load_params(folder / SAVED if state else params), profile, root)  # before any write
    text = (header(profile, params) + yaml.safe_dump(merged, sort_keys=False)).encode()
    if state is None:
        _write_bytes(folder / SAVED, base)
    write_json(folder / STATE, {"profile": profile, "written_sha256": _sha(text), "saved_sha256": _sha(base)})
    _write_bytes(params, text)
    return (f"profile {profile!r} in force: {params} rewritten from {PROFILES_DIR}/{profile}.yaml over your own, "
            f"which is kept in {folder / SAVED}; `reinvbc params --use default` puts it back")


def base_params(params: str | Path = "params.yaml") -> dict:
    """The user's own parameters: the saved original while a profile is in force, else ``params`` itself."""
    params = Path(params)
    saved = params.parent / STATE_DIR / SAVED
    return load_params(saved if _state(params) and saved.is_file() else params)

