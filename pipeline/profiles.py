"""Parameter profiles: ``profiles/<name>.yaml`` overlays of the ``params.yaml`` keys they change.

``reinvbc params --profile NAME`` writes the merged file; ``default`` is ``params.yaml`` as it is. A profile is
validated merged over the base (:func:`pipeline.config.check_params`), its problems named after the profile's file;
``reinvbc params --check`` checks the base and every profile.
"""

from __future__ import annotations

import copy
from pathlib import Path

from pipeline.config import check_params, load_params
from pipeline.schema import show
from pipeline.yamlfile import read_yaml

PROFILES_DIR = "profiles"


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
