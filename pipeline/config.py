"""``params.yaml`` → typed, validated configuration per stage. Library modules never read the file.

``params.yaml`` is grouped by stage (DVC tracks each stage's keys). Profiles (``profiles/*.yaml``), overlays of
the keys they change, are applied by :mod:`pipeline.profiles`.

Every value is checked against its field's type hint and declared range (:mod:`pipeline.schema`) and every
problem of the file is reported at once, one line each (``params.yaml: dynamics.batch = 0: must be an integer
>= 1``). :func:`load_params` checks the whole file, so each stage refuses a bad file before it does any work,
whichever section is wrong; ``reinvbc params --check`` checks it and every profile.
"""

from __future__ import annotations

import dataclasses
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pipeline.canbus.decode import DecodeParams
from pipeline.canbus.logs import WRITE_FORMATS
from pipeline.canbus.quality import QualityLimits
from pipeline.dynamics.stage_params import DynamicsConfig, dynamics_config
from pipeline.names import TRACK_NAMES
from pipeline.schema import DEVICE, DEVICES, FOLDER_NAME, ConfigError, param, show, split, unknown_keys, values_of
from pipeline.yamlfile import read_yaml

if TYPE_CHECKING:  # the simulator (numba) loads only for the stages that simulate
    from pipeline.sim.campaign import CampaignParams

SECTIONS = ("collect", "decode", "dynamics", "policy", "evaluate")  #: the top-level keys of ``params.yaml``
COLLECT_FORMATS = ("blf", "asc", "log", "trc", "csv")  #: log formats the collect stage writes


def load_params(path: str | Path = "params.yaml") -> dict[str, Any]:
    """The parsed parameter file, every section validated; one clear error for a missing file, a YAML syntax error
    (with its line and column) or a document that is not a mapping, one line per bad value."""
    path = Path(path)
    doc = read_yaml(path, "parameter file")
    if not isinstance(doc, dict):
        got = "it is empty" if doc is None else f"got {show(doc)}"
        raise ValueError(f"{path}: expected a mapping of stage sections ({', '.join(SECTIONS)}); {got}")
    check_params(doc, str(path))
    return doc


def check_params(params: dict, source: str = "params") -> None:
    """Raise one :class:`ConfigError` listing every problem of every section of ``params`` (read from ``source``)."""
    problems = unknown_keys(params, SECTIONS, "")
    for build in (collect_config, decode_config, dynamics_config, policy_config, evaluate_config):
        try:
            build(params, source)
        except ConfigError as exc:
            problems += exc.raw
    if problems:
        raise ConfigError(source, problems)


def _raise(source: str, problems: list[str]) -> None:
    if problems:
        raise ConfigError(source, problems)


@dataclasses.dataclass(frozen=True)
class CollectConfig:
    """The ``collect`` stage: the campaign, the log format and optional bus faults."""

    campaign: CampaignParams
    log_format: str = param("blf", choices=COLLECT_FORMATS)
    start_time: str = "2026-06-01T09:00:00+00:00"  #: ISO 8601 with a UTC offset: the first log's wall clock
    noise_scale: float = param(1.0, ge=0.0)  #: sensor noise multiplier
    fault_drop: float = param(0.0, ge=0.0, le=1.0)  #: bus faults per frame
    fault_bad_checksum: float = param(0.0, ge=0.0, le=1.0)


def collect_config(params: dict, source: str = "params") -> CollectConfig:
    """Validated ``collect`` section (``campaign`` is the campaign's name)."""
    from pipeline.sim.campaign import CampaignParams

    sec, problems = values_of(params, "collect")
    if isinstance(sec.get("start_time"), datetime):  # an unquoted YAML timestamp
        sec["start_time"] = sec["start_time"].isoformat()
    (camp, outer), errs = split(sec, "collect", [(CampaignParams, ()), (CollectConfig, ("campaign",))],
                                 {"name": "campaign"})
    _raise(source, problems + errs)
    cfg = CollectConfig(CampaignParams(**camp), **outer)
    c = cfg.campaign
    if c.val_runs_per_cell >= c.runs_per_cell:
        problems.append(f"collect.val_runs_per_cell = {c.val_runs_per_cell}: must be fewer than runs_per_cell "
                        f"({c.runs_per_cell})")
    try:
        aware = datetime.fromisoformat(cfg.start_time).tzinfo is not None
    except ValueError:
        aware = False
    if not aware:
        problems.append(f"collect.start_time = {show(cfg.start_time)}: must be an ISO 8601 time with a UTC offset, "
                        "e.g. '2026-06-01T09:00:00+00:00'")
    _raise(source, problems)
    return cfg


@dataclasses.dataclass(frozen=True)
class DecodeConfig:
    """The ``decode`` stage: which DBC and map, segmentation and gate settings, parallelism."""

    signals: str = "data/dbc/signals.yaml"
    dbc: str | None = None  #: default: the DBC the signal map names
    params: DecodeParams = dataclasses.field(default_factory=DecodeParams)
    workers: int = param(2, ge=1)
    val_share: float = param(1 / 6, ge=0.0, lt=1.0)  #: validation share for logs without a run sheet
    strict: bool = False
    #: further campaign folders beside the first input (iteration loop)
    extra_campaigns: tuple[str, ...] = param((), pattern=FOLDER_NAME, describe="a folder name under data/raw")

    def as_params(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["params"] = dataclasses.asdict(self.params)
        return d


def decode_config(params: dict, source: str = "params") -> DecodeConfig:
    """Validated ``decode`` section (``limits``: the quality gate)."""
    sec, problems = values_of(params, "decode")
    lim, lim_problems = values_of(sec, "limits", "decode.")
    (prm, kw), errs = split(sec, "decode", [(DecodeParams, ("limits",)), (DecodeConfig, ("params",))],
                            extra=("limits",))
    (lim_kw,), lim_errs = split(lim, "decode.limits", [(QualityLimits, ())])
    _raise(source, problems + lim_problems + errs + lim_errs)
    cfg = DecodeConfig(params=DecodeParams(**prm, limits=QualityLimits(**lim_kw)), **kw)
    if cfg.params.brake_off_n > cfg.params.brake_on_n:
        problems.append(f"decode.brake_off_n = {cfg.params.brake_off_n:g}: must be at most brake_on_n "
                        f"({cfg.params.brake_on_n:g}): a press is released below it")
    _raise(source, problems)
    return cfg


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """The ``train_policy`` stage: SAC (``sac``), the roll-out schedule (``train``), seeds and simulator checks."""

    sac: Any = None  # SACParams
    train: Any = None  # PolicyTrainParams (its ``seed`` is set per entry of ``seeds``)
    #: one policy per seed; learning curves show mean +- SE across them
    seeds: tuple[int, ...] = param((0,), ge=0, min_len=1)
    check_speed_kmh: float = param(40.0, gt=0.0)  #: simulator check: the in-distribution scenarios at this speed
    #: noise seeds of the simulator check (repetitions per scenario)
    check_seeds: tuple[int, ...] = param((1, 2), ge=0, min_len=1)
    #: which best policy the stage writes: ``sim`` (best simulator check score), ``bar`` (best by the ABS bar on the
    #: check) or ``model`` (best model return)
    output: str = param("sim", choices=("sim", "bar", "model"))
    steering_ratio: float = param(15.5, gt=0.0)  #: N_s of the car, for the reward's expected yaw rate
    wheelbase_m: float = param(2.68, gt=0.0)
    model_sample: bool = False  #: sample the dynamics model's Gaussian in roll-outs (else its mean)
    device: str = param("auto", pattern=DEVICE, describe=DEVICES)
    threads: int = param(2, ge=1)

    resolved_device = DynamicsConfig.resolved_device


def policy_config(params: dict, source: str = "params") -> PolicyConfig:
    """Validated ``policy`` section: SAC keys and roll-out keys sit side by side in the file."""
    from pipeline.policy.sac import SACParams
    from pipeline.policy.train import PolicyTrainParams

    sec, problems = values_of(params, "policy")
    (sac, tr, kw), errs = split(sec, "policy", [(SACParams, ()), (PolicyTrainParams, ("seed",)),
                                                 (PolicyConfig, ("sac", "train"))])
    _raise(source, problems + errs)
    cfg = PolicyConfig(sac=SACParams(**sac), train=PolicyTrainParams(**tr), **kw)
    t = cfg.train
    if t.heading_input and cfg.sac.net != "joint":
        problems.append(f"policy.heading_input = true: needs net: joint, not {show(cfg.sac.net)} (the wheel network's "
                        "views are per step)")
    if t.recorded_share:
        try:
            t.check_recorded()
        except ValueError as exc:
            problems.append(f"policy.recorded_share = {t.recorded_share:g}: {exc}")
    if t.aug_low_kmh > t.aug_high_kmh:
        problems.append(f"policy.aug_low_kmh = {t.aug_low_kmh:g}: must be at most aug_high_kmh ({t.aug_high_kmh:g})")
    if t.warmup_iterations < t.n_step * t.decision_steps:
        problems.append(f"policy.warmup_iterations = {t.warmup_iterations}: must be >= n_step x decision_steps "
                        f"({t.n_step * t.decision_steps}): the first update needs a complete transition")
    _raise(source, problems)
    return cfg


@dataclasses.dataclass(frozen=True)
class EvaluateConfig:
    """The ``evaluate`` stage: repetitions, seeds, track, the promotion gate."""

    repetitions: int = param(5, ge=1)  #: noise seeds per scenario and controller
    seed: int = param(21, ge=0)
    track: str = param("test_track", choices=TRACK_NAMES)  #: test_track or hil_rig
    max_deviation_deg: float = param(1.5, gt=0.0)  #: safety gate, every scenario
    reality_gap: bool = True  #: the OOD suite on the HIL rig too (paper Table sim_real_diff)
    model_gap: bool = True  #: the policy's (and abs's, rule's) episodes in the learned model from the car's starts
    robustness: bool = True  #: the in-distribution suite under each variant of ROBUSTNESS (policy vs abs)
    log_campaign: bool = True  #: write the policy's in-distribution runs as a raw campaign (iteration loop)
    log_format: str = param("blf", choices=tuple(f[1:] for f in WRITE_FORMATS))


def evaluate_config(params: dict, source: str = "params") -> EvaluateConfig:
    """Validated ``evaluate`` section."""
    sec, problems = values_of(params, "evaluate")
    (kw,), errs = split(sec, "evaluate", [(EvaluateConfig, ())])
    _raise(source, problems + errs)
    return EvaluateConfig(**kw)
