"""Parameter profiles: ``profiles/<name>.yaml`` overlays of the ``params.yaml`` keys they change.

``reinvbc params --profile NAME`` writes the merged file; ``default`` is ``params.yaml`` as it is. Reading and
validating the merged parameters is :mod:`pipeline.config`'s.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

PROFILES_DIR = "profiles"


def deep_merge(base: dict, overlay: dict) -> dict:
    """``overlay`` merged into a copy of ``base`` (nested mappings merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for key, val in overlay.items():
        out[key] = deep_merge(out[key], val) if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def apply_profile(params: dict, profile: str, root: str | Path = ".") -> dict:
    """Parameters with a profile overlay applied (``default`` is the file as it is)."""
    if profile == "default":
        return params
    path = Path(root) / PROFILES_DIR / f"{profile}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (Path(root) / PROFILES_DIR).glob("*.yaml"))
        raise FileNotFoundError(f"unknown profile {profile!r}; known: default, {', '.join(known)}")
    return deep_merge(params, yaml.safe_load(path.read_text()) or {})
