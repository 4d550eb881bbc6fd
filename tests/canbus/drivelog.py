"""Hand-made drives of production cars for decode tests: frames at a real car's jittered periods.

A drive is given by functions of time (s): vehicle speed (km/h, also every wheel's) and whether the driver
brakes (``f_brake`` 500 N, through the car's brake switch: VW MQB ``ESP_05.ESP_Fahrer_bremst``, Toyota
``BRAKE_MODULE.BRAKE_PRESSED``). Neither DBC has ``GenMsgCycleTime``: each message is sent with intervals drawn
uniformly from ``period_s`` (24-32 ms by default, as measured on a real drive), its payload built by the
encoder (:class:`pipeline.canbus.encode.MessagePlan`: counters and checksums as the map says).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from cantools.database.can import Database

from pipeline.canbus.dbc import load_dbc
from pipeline.canbus.decode import DecodeParams, LogResult, decode_log
from pipeline.canbus.encode import message_plans
from pipeline.canbus.logs import write_log
from pipeline.canbus.signalmap import SignalMap, load_signal_map
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS, WHEELS
from tests.canbus.test_new_vehicle import VW_MAP
from tests.conftest import FIXTURES, TOYOTA_SIGNALS

VW_DBC = FIXTURES / "dbc" / "vw_mqb.dbc"
DRIVE_CHANNELS = ("v", "w_fl", "w_fr", "w_rl", "w_rr", "f_brake")
BRAKE_N = 500.0  #: the brake switch's proxy force (N)


@dataclass(frozen=True)
class Car:
    """A production DBC, a signal map of it and the map's file."""

    db: Database
    smap: SignalMap
    signals: Path


@functools.cache
def _load(path: Path) -> Database:
    return load_dbc(path)


def vw(folder: Path, *, channels: tuple[str, ...] = DRIVE_CHANNELS, extra: dict | None = None) -> Car:
    """The VW MQB DBC with a map of only ``channels`` (wheel speeds, v and the brake switch by default) and the
    map's ``extra`` keys; skips the test when the shared fixtures are absent."""
    if not VW_DBC.is_file():
        pytest.skip(f"shared fixtures not found at {FIXTURES}")
    doc = {"dbc": str(VW_DBC), "vehicle": "vw_mqb", "channels": {c: VW_MAP["channels"][c] for c in channels},
           **(extra or {})}
    path = folder / "vw_drive.yaml"
    path.write_text(yaml.safe_dump(doc))
    return Car(_load(VW_DBC), load_signal_map(path), path)


def toyota() -> Car:
    """The Toyota DBC (``tests/fixtures/dbc``) with its full map."""
    smap = load_signal_map(TOYOTA_SIGNALS)
    return Car(_load(smap.dbc_path), smap, TOYOTA_SIGNALS)


def drive(car: Car, duration_s: float, v_kmh: Callable[[float], float],
          braking: Callable[[float], bool] = lambda t: False, *, period_s: tuple[float, float] = (0.024, 0.032),
          seed: int = 0, start: float = 1.7e9, dropouts: dict[str, tuple[float, float]] | None = None,
          messages: tuple[str, ...] | None = None) -> list[can.Message]:
    """Time-ordered frames of the map's messages (or ``messages``) over ``duration_s``; ``dropouts`` removes a
    message's frames in ``[t_from, t_to)`` (s)."""
    rng = np.random.default_rng(seed)
    iv, ib = OBS_CHANNELS.index("v"), OBS_CHANNELS.index("f_brake")
    iw = [OBS_CHANNELS.index(f"w_{w}") for w in WHEELS]
    passive = np.full(len(ACTION_CHANNELS), 3)
    out = []
    for plan in message_plans(car.db, car.smap):
        if messages is not None and plan.name not in messages:
            continue
        n = int(duration_s / period_s[0]) + 2
        times = rng.uniform(0, period_s[1]) + np.cumsum(np.r_[0.0, rng.uniform(*period_s, n)])
        lo, hi = (dropouts or {}).get(plan.name, (np.inf, np.inf))
        times = times[(times < duration_s) & ~((times >= lo) & (times < hi))]
        for k, t in enumerate(times):
            frame = np.zeros(len(OBS_CHANNELS))
            frame[[iv, *iw]] = max(v_kmh(t), 0.0)
            frame[ib] = BRAKE_N * bool(braking(t))
            out.append(can.Message(timestamp=start + float(t), arbitration_id=plan.msg.frame_id,
                                   is_extended_id=False, data=bytes(plan.encode(k, frame, passive)), channel=0))
    return sorted(out, key=lambda m: m.timestamp)


def decode_drive(folder: Path, car: Car, msgs: list[can.Message], *, name: str = "drive.blf",
                 prm: DecodeParams | None = None) -> LogResult:
    """Write ``msgs`` as ``folder/name`` and decode it with the car's DBC and map."""
    return decode_log(write_log(folder / name, msgs), car.db, car.smap, prm)


def stop_at(t_brake: float, t_stop: float, v0: float) -> Callable[[float], float]:
    """Speed (km/h): ``v0`` until ``t_brake``, linear down to 0 at ``t_stop``, then standing."""
    return lambda t: v0 if t < t_brake else max(v0 * (t_stop - t) / (t_stop - t_brake), 0.0)
