"""``params.yaml`` → typed, validated configuration per stage. Library modules never read the file.

``params.yaml`` is grouped by stage (DVC tracks each stage's keys). Profiles (``profiles/*.yaml``), overlays of
the keys they change, are applied by :mod:`pipeline.profiles`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from pipeline.canbus.decode import DecodeParams
from pipeline.canbus.quality import QualityLimits
from pipeline.names import CONTROLLER_NAMES, SCENARIO_NAMES

if TYPE_CHECKING:  # the simulator (numba) loads only for the stages that simulate
    from pipeline.sim.campaign import CampaignParams


def load_params(path: str | Path = "params.yaml") -> dict[str, Any]:
    """The parsed parameter file, with a clear error when it is missing or not a mapping."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"parameter file not found: {path}")
    doc = yaml.safe_load(path.read_text())
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping of stage sections")
    return doc


def _build(cls: type, section: dict, where: str) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(section) - set(fields))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; allowed: {sorted(fields)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in section.items()}
    return cls(**kwargs)


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """The ``collect`` stage: the campaign, the log format and optional bus faults."""

    campaign: CampaignParams
    log_format: str = "blf"
    start_time: str = "2026-06-01T09:00:00+00:00"
    noise_scale: float = 1.0
    fault_drop: float = 0.0
    fault_bad_checksum: float = 0.0


def collect_config(params: dict) -> CollectConfig:
    """Validated ``collect`` section."""
    from pipeline.sim.campaign import CampaignParams

    sec = dict(params.get("collect") or {})
    outer = {k: sec.pop(k) for k in ("log_format", "start_time", "noise_scale", "fault_drop",
                                     "fault_bad_checksum") if k in sec}
    if "campaign" in sec:
        sec["name"] = sec.pop("campaign")
    camp = _build(CampaignParams, sec, "params collect")
    for c in camp.controllers:
        if c not in CONTROLLER_NAMES:
            raise ValueError(f"params collect.controllers: unknown controller {c!r}; "
                             f"known: {list(CONTROLLER_NAMES)}")
    for s in camp.scenarios:
        if s not in SCENARIO_NAMES:
            raise ValueError(f"params collect.scenarios: unknown scenario {s!r}; known: {list(SCENARIO_NAMES)}")
    cfg = CollectConfig(camp, **outer)
    if cfg.log_format not in ("blf", "asc", "log", "trc", "csv"):
        raise ValueError(f"params collect.log_format: {cfg.log_format!r} is not a writable log format")
    return cfg


@dataclasses.dataclass(frozen=True)
class DecodeConfig:
    """The ``decode`` stage: which DBC and map, segmentation and gate settings, parallelism."""

    signals: str = "data/dbc/signals.yaml"
    dbc: str | None = None  #: default: the DBC the signal map names
    params: DecodeParams = dataclasses.field(default_factory=DecodeParams)
    workers: int = 2
    val_share: float = 1 / 6  #: validation share for logs without a run sheet
    strict: bool = False
    extra_campaigns: tuple[str, ...] = ()  #: further campaign folders beside the first input (iteration loop)

    def as_params(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["params"] = dataclasses.asdict(self.params)
        return d


def decode_config(params: dict) -> DecodeConfig:
    """Validated ``decode`` section."""
    sec = dict(params.get("decode") or {})
    limits = _build(QualityLimits, sec.pop("limits", {}) or {}, "params decode.limits")
    seg_keys = {f.name for f in dataclasses.fields(DecodeParams)} - {"limits"}
    seg = {k: sec.pop(k) for k in list(sec) if k in seg_keys}
    prm = _build(DecodeParams, seg, "params decode")
    prm = dataclasses.replace(prm, limits=limits)
    cfg = _build(DecodeConfig, {**sec, "params": prm}, "params decode")
    if cfg.workers < 1:
        raise ValueError("params decode.workers must be >= 1")
    if any(not isinstance(c, str) or not c or "/" in c or c.startswith(".") for c in cfg.extra_campaigns):
        raise ValueError("params decode.extra_campaigns: folder names under data/raw (no paths)")
    return cfg


@dataclasses.dataclass(frozen=True)
class DynamicsConfig:
    """The ``train_dynamics`` stage: architecture, training and the baselines."""

    h: int = 20
    hidden: int = 128
    fc: tuple[int, ...] = (128, 128)
    dropout: float = 0.1
    latent: int = 0  #: per-episode latent size (0: none; ``pipeline/dynamics/model.py``)
    graph: str = "gru"  #: ``gru`` (the paper's four GRU modules) or ``physics`` (``pipeline/dynamics/physics.py``)
    substeps: int = 5  #: ``physics`` only: sub-steps of the braking equations per 20 ms step
    train: Any = None  # TrainParams
    baselines: bool = True
    ensemble_members: int = 7
    ensemble_epochs: int = 30
    ensemble_lr: float = 1e-3
    device: str = "auto"  #: auto = CUDA when available
    threads: int = 2  #: CPU threads for torch
    plots: int = 6  #: validation episodes drawn

    def resolved_device(self) -> str:
        import torch

        if self.device == "auto":
            return "cuda" if torch.cuda.is_available() else "cpu"
        return self.device


def dynamics_config(params: dict) -> DynamicsConfig:
    """Validated ``dynamics`` section."""
    from pipeline.dynamics.train import TrainParams

    sec = dict(params.get("dynamics") or {})
    train_keys = {f.name for f in dataclasses.fields(TrainParams)}
    tp = _build(TrainParams, {k: sec.pop(k) for k in list(sec) if k in train_keys}, "params dynamics")
    cfg = _build(DynamicsConfig, {**sec, "train": tp}, "params dynamics")
    if cfg.h < 2 or tp.m < 1 or tp.epochs < 1 or cfg.latent < 0 or tp.kl_weight < 0:
        raise ValueError("params dynamics: need h >= 2, m >= 1, epochs >= 1, latent >= 0, kl_weight >= 0")
    from pipeline.dynamics.graph import GRAPHS

    if cfg.graph not in GRAPHS:
        raise ValueError(f"params dynamics: graph {cfg.graph!r} unknown; known: {', '.join(GRAPHS)}")
    if cfg.graph == "physics" and (cfg.latent or cfg.substeps < 1):
        raise ValueError("params dynamics: the physics graph draws recorded worlds (latent must be 0), substeps >= 1")
    return cfg


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """The ``train_policy`` stage: SAC (``sac``), the roll-out schedule (``train``), seeds and simulator checks."""

    sac: Any = None  # SACParams
    train: Any = None  # PolicyTrainParams (its ``seed`` is set per entry of ``seeds``)
    seeds: tuple[int, ...] = (0,)  #: one policy per seed; learning curves show mean +- SE across them
    check_speed_kmh: float = 40.0  #: simulator check: the in-distribution scenarios at this speed
    check_seeds: tuple[int, ...] = (1, 2)  #: noise seeds of the simulator check (repetitions per scenario)
    #: which best policy the stage writes: ``sim`` (best simulator check score), ``bar`` (best by the ABS bar on the
    #: check) or ``model`` (best model return)
    output: str = "sim"
    steering_ratio: float = 15.5  #: N_s of the car, for the reward's expected yaw rate
    wheelbase_m: float = 2.68
    model_sample: bool = False  #: sample the dynamics model's Gaussian in roll-outs (else its mean)
    device: str = "auto"
    threads: int = 2

    resolved_device = DynamicsConfig.resolved_device


def policy_config(params: dict) -> PolicyConfig:
    """Validated ``policy`` section: SAC keys and roll-out keys sit side by side in the file."""
    from pipeline.policy.sac import SACParams
    from pipeline.policy.train import PolicyTrainParams

    sec = dict(params.get("policy") or {})
    parts = {}
    for name, cls in (("sac", SACParams), ("train", PolicyTrainParams)):
        keys = {f.name for f in dataclasses.fields(cls)} - {"seed"}
        parts[name] = _build(cls, {k: sec.pop(k) for k in list(sec) if k in keys}, "params policy")
    cfg = _build(PolicyConfig, {**sec, **parts}, "params policy")
    from pipeline.policy.nets import NETS

    if not cfg.seeds or cfg.output not in ("sim", "bar", "model") or cfg.sac.net not in NETS:
        raise ValueError(f"params policy: need at least one seed, output 'sim', 'bar' or 'model', and net one of "
                         f"{NETS}")
    t = cfg.train
    from pipeline.policy.augment import MODES
    from pipeline.policy.decisions import KINDS
    from pipeline.policy.features import SCALES

    for key, value, known in (("decisions", t.decisions, KINDS), ("aug_mode", t.aug_mode, MODES),
                              ("input_scales", t.input_scales, SCALES)):
        if value not in known:
            raise ValueError(f"params policy.{key}: {value!r} is not one of {', '.join(known)}")
    if t.heading_input and cfg.sac.net != "joint":
        raise ValueError("params policy.heading_input needs net: joint (the wheel network's views are per step)")
    if t.recorded_share:
        t.check_recorded()
    if len(t.slip_band) != 2 or not 0.0 <= t.slip_band[0] < t.slip_band[1]:
        raise ValueError(f"params policy.slip_band: need [low, high] with 0 <= low < high, got {list(t.slip_band)}")
    if t.iterations < 1 or t.envs < 1 or t.n_step < 1 or t.decision_steps < 1 or t.aug_low_kmh > t.aug_high_kmh \
            or not 0.0 <= t.recorded_share < 1.0 or t.warmup_iterations < t.n_step * t.decision_steps:
        raise ValueError("params policy: need iterations >= 1, envs >= 1, n_step >= 1, decision_steps >= 1, "
                         "aug_low_kmh <= aug_high_kmh, 0 <= recorded_share < 1 and warmup_iterations >= n_step x "
                         "decision_steps (the first update needs a complete transition)")
    return cfg


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
    """The ``evaluate`` stage: repetitions, seeds, track, the promotion gate."""

    repetitions: int = 5  #: noise seeds per scenario and controller
    seed: int = 21
    track: str = "test_track"  #: test_track or hil_rig
    max_deviation_deg: float = 1.5  #: safety gate, every scenario
    reality_gap: bool = True  #: the OOD suite on the HIL rig too (paper Table sim_real_diff)
    model_gap: bool = True  #: the policy's (and abs's, rule's) episodes in the learned model from the car's starts
    robustness: bool = True  #: the in-distribution suite under each variant of ROBUSTNESS (policy vs abs)
    log_campaign: bool = True  #: write the policy's in-distribution runs as a raw campaign (iteration loop)
    log_format: str = "blf"


def evaluate_config(params: dict) -> EvaluateConfig:
    """Validated ``evaluate`` section."""
    from pipeline.sim.campaign import TRACKS

    cfg = _build(EvaluateConfig, dict(params.get("evaluate") or {}), "params evaluate")
    if cfg.repetitions < 1 or cfg.track not in TRACKS:
        raise ValueError(f"params evaluate: need repetitions >= 1 and track in {sorted(TRACKS)}")
    from pipeline.canbus.logs import WRITE_FORMATS

    if f".{cfg.log_format}" not in WRITE_FORMATS:
        raise ValueError(f"params evaluate.log_format: one of {[f[1:] for f in WRITE_FORMATS]}")
    return cfg
