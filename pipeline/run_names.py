"""MLflow run names that say what differs between runs: stage, what it worked on, profile and parameters.

``<stage> <what> [<profile> <digest>]``, e.g. ``train_policy seed 3 [tiny 4f2a1c]``, ``evaluate policy v3
[paper 0b9e12]``: ``<profile>`` is the profile the params file holds (:func:`pipeline.profiles.active_profile`,
``default`` for the user's own file) and ``<digest>`` six hex digits of the SHA-256 of the stage's own parameter
section, so two runs of a stage with different parameters never share a name even under one profile. Runs are
found by tags (``stage``, content hashes), never by name: a name is for people.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def params_digest(section: Mapping[str, Any] | None) -> str:
    """Six hex digits of the SHA-256 of ``section`` as canonical JSON (sorted keys): equal for equal params."""
    text = json.dumps(section or {}, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:6]


def profile_of(params_path: str | Path) -> str:
    """The profile ``params_path`` holds (``default`` when it names none, or cannot be read)."""
    from pipeline.profiles import active_profile

    try:
        return active_profile(params_path)
    except OSError:
        return "default"


def profile_tag(params_path: str | Path) -> dict[str, str]:
    """The run tag ``profile`` (the UI's search: ``tags.profile = 'tiny'``): :func:`profile_of` ``params_path``."""
    return {"profile": profile_of(params_path)}


def run_name(stage: str, what: str, params_path: str | Path, section: Mapping[str, Any] | None) -> str:
    """``<stage> <what> [<profile> <digest>]`` (module docstring); ``what`` may be empty."""
    head = f"{stage} {what}".strip()
    return f"{head} [{profile_of(params_path)} {params_digest(section)}]"
