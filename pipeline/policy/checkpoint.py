"""Saving and loading a braking policy without pickle: actor weights and normalisation as tensors
(``torch.load(weights_only=True)``) plus a JSON config (h, widths, provenance)."""

from __future__ import annotations

import json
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
    doc = read_artefact_config(folder, (WEIGHTS, CONFIG), FORMAT, list(OBS_CHANNELS), "policy")
    state = torch.load(folder / WEIGHTS, map_location=device, weights_only=True)
    h = int(doc["h"])
    net = doc.get("net", "joint")  # configs written before the key existed hold joint networks
    try:
        heading = bool(doc.get("heading_input", False))  # configs before the key: no heading input
        actor = Actor(state_dim(h, heading), tuple(doc["hidden"]), net).to(device)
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


def read_config(folder: str | Path) -> dict:
    """The policy's ``config.json`` (provenance: dynamics run, dataset digest, chosen iteration...)."""
    return json.loads((Path(folder) / CONFIG).read_text())
