"""Saving and loading a dynamics model without pickle: tensors (``torch.load(weights_only=True)``) + JSON config."""

from __future__ import annotations

from pathlib import Path

import torch

from pipeline.contract import OBS_CHANNELS
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.fileio import read_artefact_config, write_json, write_tensors

WEIGHTS, CONFIG = "model.pt", "config.json"
FORMAT = "reinvbc-dynamics/1"


def save(model: DynamicsModel, folder: str | Path, extra: dict | None = None) -> Path:
    """``folder/model.pt`` (state dict: weights and normalisation) and ``folder/config.json``, atomically."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_tensors(folder / WEIGHTS, {k: v.detach().cpu() for k, v in model.state_dict().items()})
    write_json(folder / CONFIG, {"format": FORMAT, "channels": list(OBS_CHANNELS), "model": model.cfg.to_json(),
                                 **(extra or {})})
    return folder


def load(folder: str | Path, device: str = "cpu") -> DynamicsModel:
    """The model saved in ``folder``; a config that does not fit the weights (or this code) is a clear error."""
    folder = Path(folder)
    doc = read_artefact_config(folder, (WEIGHTS, CONFIG), FORMAT, list(OBS_CHANNELS), "dynamics model")
    cfg = ModelConfig.from_json(doc["model"])
    state = torch.load(folder / WEIGHTS, map_location=device, weights_only=True)
    norm = {k: state[k] for k in ("obs_mean", "obs_std", "delta_mean", "delta_std")}
    model = DynamicsModel(cfg, norm).to(device)
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"{folder}: the weights do not fit the saved config (h={cfg.h}, hidden={cfg.hidden}, "
                         f"fc={cfg.fc}): {str(exc).splitlines()[0]}") from None
    model.eval()
    return model
