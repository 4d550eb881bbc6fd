"""The ``dynamics`` section of ``params.yaml`` → :class:`DynamicsConfig` (the ``train_dynamics`` stage; read through
:mod:`pipeline.config`, which checks the whole file)."""

from __future__ import annotations

import dataclasses
from typing import Any

from pipeline.dynamics.graph import GRAPHS, WORLD_MODES
from pipeline.schema import DEVICE, DEVICES, ConfigError, param, split, values_of


def _raise(source: str, problems: list[str]) -> None:
    if problems:
        raise ConfigError(source, problems)


@dataclasses.dataclass(frozen=True)
class DynamicsConfig:
    """The ``train_dynamics`` stage: architecture, training and the baselines."""

    h: int = param(20, ge=2)  #: stacked observations
    hidden: int = param(128, ge=1)  #: GRU width per module
    fc: tuple[int, ...] = param((128, 128), ge=1, min_len=1)  #: head layer widths
    dropout: float = param(0.1, ge=0.0, lt=1.0)
    latent: int = param(0, ge=0)  #: per-episode latent size (0: none; ``pipeline/dynamics/model.py``)
    #: ``gru`` (the paper's four GRU modules) or ``physics`` (``pipeline/dynamics/physics.py``)
    graph: str = param("gru", choices=tuple(GRAPHS))
    substeps: int = param(5, ge=1)  #: ``physics`` only: sub-steps of the braking equations per 20 ms step
    sensor_lag: bool = False  #: ``physics`` only: the speed sensors read late; the roll-out carries the car's speeds
    #: ``physics`` only: ``run`` (a free friction level per recorded run, one tyre shape) or ``surface`` (one world
    #: and tyre shape per recorded surface, each run within ``world_spread`` of it; ``pipeline/dynamics/worlds.py``)
    worlds: str = param("run", choices=WORLD_MODES)
    world_spread: float = param(0.1, gt=0.0, le=1.0)  #: ``surface`` worlds: a run within this share of its road
    pitch: bool = False  #: ``physics`` only: the load transfer follows the body's pitch, the accelerometer tilts
    valve_delay: bool = False  #: ``physics`` only: a valve code acts a fitted share of a step late
    car: Any = None  #: ``physics`` only: the car's data sheet (``pipeline/dynamics/datasheet.py``); None: gains fitted
    coupled: bool = False  #: ``physics`` only: the body brakes with the tyre force after the wheels' sub-step
    planar: bool = False  #: ``physics`` only, with ``car``: the body moves in the plane (``planar.py``)
    #: ``surface`` worlds only: a surface's road materials, ``{surface: [left, right]}`` (``worlds.py``); None: none
    materials: Any = None
    #: ``physics`` only: where the fitted sensor lags and valve delay start, ``{ground_speed_ms, wheels_ms,
    #: valve_ms}`` after the pressure readings (``physics.TIMING_KEYS``); None: half a step each
    timing: Any = None
    train: Any = None  # TrainParams
    baselines: bool = True
    ensemble_members: int = param(7, ge=1)
    ensemble_epochs: int = param(30, ge=1)
    ensemble_lr: float = param(1e-3, gt=0.0)
    device: str = param("auto", pattern=DEVICE, describe=DEVICES)  #: auto = CUDA when available
    threads: int = param(2, ge=1)  #: CPU threads for torch
    plots: int = param(6, ge=0)  #: validation episodes drawn

    def known_gains(self) -> tuple[float, ...]:
        """The physics graph's gains from ``car`` (``datasheet.KEYS``); () when none is given or the graph is GRU."""
        from pipeline.dynamics.datasheet import DataSheet

        if self.car is None or self.graph != "physics":
            return ()
        if not isinstance(self.car, dict):
            raise ValueError(f"dynamics.car: {self.car!r} is not a mapping of the car's data sheet (or null)")
        return DataSheet.from_mapping(self.car).gains()

    def timing_start(self) -> tuple[float, ...]:
        """``timing`` as ``(ground speed, wheels, valve)`` ms; () when none is given or the graph is GRU."""
        from pipeline.dynamics.physics import STEP_MS, TIMING_KEYS

        if self.timing is None or self.graph != "physics":
            return ()
        if not isinstance(self.timing, dict) or sorted(self.timing) != sorted(TIMING_KEYS):
            raise ValueError(f"dynamics.timing: {self.timing!r} is not a mapping of {', '.join(TIMING_KEYS)} (or "
                             "null)")
        bad = [k for k in TIMING_KEYS if not isinstance(self.timing[k], int | float) or isinstance(
            self.timing[k], bool) or not 0.0 < self.timing[k] < STEP_MS]
        if bad:
            raise ValueError(f"dynamics.timing: {', '.join(bad)} must be a number of ms strictly between 0 and "
                             f"{STEP_MS:g} (one step)")
        return tuple(float(self.timing[k]) for k in TIMING_KEYS)

    def road_materials(self) -> tuple[tuple[str, str, str], ...]:
        """``materials`` as ``((surface, left, right), ...)``; () when none are given or the graph is GRU."""
        if self.materials is None or self.graph != "physics":
            return ()
        ok = isinstance(self.materials, dict) and all(
            isinstance(v, list | tuple) and len(v) == 2 and all(isinstance(x, str) and x for x in v)
            for v in self.materials.values())
        if not ok:
            raise ValueError(f"dynamics.materials: {self.materials!r} is not a mapping of surface -> [left, right] "
                             "road materials (or null)")
        if self.worlds != "surface":
            raise ValueError("dynamics.materials: road materials build surface worlds; set dynamics.worlds: surface")
        return tuple((str(k), v[0], v[1]) for k, v in self.materials.items())

    def resolved_device(self) -> str:
        import torch

        if self.device == "auto":
            return "cuda" if torch.cuda.is_available() else "cpu"
        return self.device


def dynamics_config(params: dict, source: str = "params") -> DynamicsConfig:
    """Validated ``dynamics`` section."""
    from pipeline.dynamics.train import TrainParams

    sec, problems = values_of(params, "dynamics")
    (tp, kw), errs = split(sec, "dynamics", [(TrainParams, ()), (DynamicsConfig, ("train",))])
    _raise(source, problems + errs)
    cfg = DynamicsConfig(**kw, train=TrainParams(**tp))
    try:
        cfg.known_gains()
        cfg.road_materials()
        cfg.timing_start()
    except ValueError as e:
        _raise(source, [str(e)])
    if cfg.planar and cfg.graph == "physics" and cfg.car is None:
        _raise(source, ["dynamics.planar: the body in the plane needs the car's data sheet (dynamics.car)"])
    if cfg.graph == "physics" and cfg.latent:
        _raise(source, [f"dynamics.latent = {cfg.latent}: must be 0 with graph: physics (the physics graph draws "
                        "recorded worlds)"])
    return cfg
