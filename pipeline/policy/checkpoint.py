"""Saving and loading a braking policy without pickle: actor weights and normalisation as tensors
(``torch.load(weights_only=True)``) plus a JSON config (h, widths, provenance). A cut, damaged or foreign file is
a ``ValueError`` naming it; a file holding pickled objects other than tensors is refused unread (``weights_only``).
``digests`` hashes the two files: the registry records them at registration (``train_policy.log_and_register``)
and every later reader of the weights checks against them (``deploy/anchor.py``).
"""

from __future__ import annotations

import json
import pickle
import warnings
from pathlib import Path

import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.fileio import read_artefact_config, write_json, write_tensors
from pipeline.policy.act import Policy
from pipeline.policy.decisions import describe
from pipeline.policy.features import state_dim
from pipeline.policy.nets import Actor

WEIGHTS, CONFIG = "policy.pt", "config.json"
FORMAT = "reinvbc-policy/2"  #: /2: the input carries the slip per step and wheel (features.py)
#: the key each file's SHA-256 is recorded under (model-version tags, a bundle's ``registered`` record)
DIGESTS = {"weights_sha256": WEIGHTS, "config_sha256": CONFIG}


def save(policy: Policy, folder: str | Path, hidden: tuple[int, ...], extra: dict | None = None) -> Path:
    """``folder/policy.pt`` (actor weights, ``obs_mean``/``obs_std``) and ``folder/config.json``, atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {f"actor.{k}": v.detach().cpu() for k, v in policy.actor.state_dict().items()}
    state |= {"obs_mean": policy.obs_mean.detach().cpu(), "obs_std": policy.obs_std.detach().cpu()}
    write_tensors(folder / WEIGHTS, state)
    write_json(folder / CONFIG, {"format": FORMAT, "channels": list(OBS_CHANNELS), "h": policy.h,
                                 "hidden": list(hidden), "net": policy.actor.kind,
                                 "decisions": describe(policy.decisions), "heading_input": policy.heading,
                                 "steering_ratio": policy.steering_ratio, "wheelbase_m": policy.wheelbase_m,
                                 **(extra or {})})
    return folder


def load(folder: str | Path, device: str = "cpu") -> Policy:
    """The policy saved in ``folder``; a config that does not fit the weights (or this code) is a clear error."""
    folder = Path(folder)
    try:
        doc = read_artefact_config(folder, (WEIGHTS, CONFIG), FORMAT, list(OBS_CHANNELS), "policy")
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{folder / CONFIG}: not valid JSON ({_reason(exc)}); the file is cut or damaged") from None
    state = read_weights(folder / WEIGHTS, device)
    try:
        h = int(doc["h"])
        hidden = tuple(int(n) for n in doc["hidden"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{folder / CONFIG}: no valid 'h' and 'hidden' ({_reason(exc)})") from None
    net = doc.get("net", "joint")  # configs written before the key existed hold joint networks
    try:
        heading = bool(doc.get("heading_input", False))  # configs before the key: no heading input
        actor = Actor(state_dim(h, heading), hidden, net).to(device)
    except ValueError as exc:  # an unknown network kind
        raise ValueError(f"{folder}/{CONFIG}: {exc}") from None
    try:
        actor.load_state_dict({k.removeprefix("actor."): v for k, v in state.items() if k.startswith("actor.")})
    except RuntimeError as exc:
        raise ValueError(f"{folder}: the weights do not fit the saved config (h={h}, hidden={doc['hidden']}, "
                         f"net={net}): {str(exc).splitlines()[0]}") from None
    kind = (doc.get("decisions") or {"kind": "valve"})["kind"]  # configs before the key: valve codes
    try:
        return Policy(actor, state["obs_mean"], state["obs_std"], h, kind, heading,
                      float(doc.get("steering_ratio", 15.5)), float(doc.get("wheelbase_m", 2.68)))
    except ValueError as exc:
        raise ValueError(f"{folder}/{CONFIG}: {exc}") from None


def read_weights(path: Path, device: str = "cpu") -> dict[str, torch.Tensor]:
    """The tensors of a ``policy.pt`` (``obs_mean``, ``obs_std``, ``actor.*``), loaded without unpickling anything
    else; a cut, damaged, foreign or pickle-carrying file is a ``ValueError`` naming it."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # torch's notes on the pickle protocol of foreign files
            state = torch.load(path, map_location=device, weights_only=True)
    except PermissionError:
        raise ValueError(f"{path}: not readable (permission denied)") from None
    except pickle.UnpicklingError:
        raise ValueError(f"{path}: holds pickled objects other than tensors; refused unread (a policy file holds "
                         f"tensors only)") from None
    except (RuntimeError, OSError, EOFError, ValueError):  # a cut zip, Errno 22 reading a cut record, junk
        raise ValueError(f"{path}: not a readable torch tensor file: cut short, damaged or of another format") from None
    bad = [k for k, v in state.items() if not torch.is_tensor(v)] if isinstance(state, dict) else None
    if bad is None or bad or not {"obs_mean", "obs_std"} <= set(state):
        raise ValueError(f"{path}: not a policy's tensors (need a dict of tensors with obs_mean, obs_std and actor.*)")
    return state


def digests(folder: str | Path) -> dict[str, str]:
    """The hex SHA-256 of the saved policy's files, by the keys of ``DIGESTS``."""
    from pipeline.canbus.dbc import file_sha256

    return {key: file_sha256(Path(folder) / name) for key, name in DIGESTS.items()}


def read_config(folder: str | Path) -> dict:
    """The policy's ``config.json`` (provenance: dynamics run, dataset digest, chosen iteration...)."""
    path = Path(folder) / CONFIG
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({_reason(exc)}); the file is cut or damaged") from None


def _reason(exc: BaseException) -> str:
    """A library's message, its first sentence only (torch appends paragraphs of advice)."""
    text = str(exc).strip()
    return text.splitlines()[0].split(". ")[0] if text else type(exc).__name__
