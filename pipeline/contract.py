"""The data contract in code (``shared/design/data-contract.md``): names, units, orders, codes, reward.

Every stage imports its vocabulary from here; nothing downstream of decode knows DBC signal names.

Axes (ISO 8855, as the simulator writes them; the shared contract's table does not state them yet): x forward,
y left, z up. ``ax < 0`` braking; ``ay``, ``yaw_rate`` and ``steer`` positive turning left; ``pitch_rate``
positive nose going down, ``roll_rate`` positive right side going down. ``ax``/``ay`` are what a body-fixed
accelerometer reads (gravity projected by pitch and roll included); ``az`` is gravity-compensated, about 0 m/s² at
rest on level ground (a raw IMU reads +9.81: a signal map converts it with ``offset: -9.80665``).
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

WHEELS: tuple[str, ...] = ("fl", "fr", "rl", "rr")
"""Wheel order: front-left, front-right, rear-left, rear-right (the paper's wheels 1..4)."""

G = 9.80665
"""Standard gravity (m/s²)."""

KMH_PER_MS = 3.6
"""km/h per m/s."""

DT_CONTROL = 0.02
"""Control and sampling period (s): 50 Hz."""


class Valve(IntEnum):
    """HCU valve command per wheel (paper Table "Discrete action choices")."""

    HOLD = 0  #: switching valve braking mode, inlet closed, outlet closed
    INCREASE = 1  #: braking mode, inlet open, outlet closed
    DECREASE = 2  #: braking mode, inlet closed, outlet open
    NO_CONTROL = 3  #: switching valve normal mode: pressure follows the master cylinder


N_VALVE_CODES = 4
N_JOINT_ACTIONS = N_VALVE_CODES ** len(WHEELS)  # 256

# Canonical channels: name -> (unit, kind). Order here is the order of the observation vector o_t.
CHANNELS: dict[str, tuple[str, str]] = {
    "v": ("km/h", "dynamic"),
    **{f"w_{w}": ("km/h", "dynamic") for w in WHEELS},
    "ax": ("m/s^2", "dynamic"),
    "ay": ("m/s^2", "dynamic"),
    "az": ("m/s^2", "dynamic"),
    "pitch_rate": ("rad/s", "dynamic"),
    "roll_rate": ("rad/s", "dynamic"),
    "yaw_rate": ("rad/s", "dynamic"),
    **{f"p_{w}": ("MPa", "dynamic") for w in WHEELS},
    "f_brake": ("N", "operational"),
    "f_acc": ("N", "operational"),
    "steer": ("rad", "operational"),
}
CONTROL_CHANNELS: dict[str, tuple[str, str]] = {f"u_{w}": ("code", "control") for w in WHEELS}

OBS_CHANNELS: tuple[str, ...] = tuple(CHANNELS)
"""The paper's observation o_t, in order (18 channels)."""
DYNAMIC_CHANNELS: tuple[str, ...] = tuple(c for c, (_, k) in CHANNELS.items() if k == "dynamic")
OPERATIONAL_CHANNELS: tuple[str, ...] = tuple(c for c, (_, k) in CHANNELS.items() if k == "operational")
ACTION_CHANNELS: tuple[str, ...] = tuple(CONTROL_CHANNELS)
WHEEL_SPEED_CHANNELS: tuple[str, ...] = tuple(f"w_{w}" for w in WHEELS)
PRESSURE_CHANNELS: tuple[str, ...] = tuple(f"p_{w}" for w in WHEELS)
UNITS: dict[str, str] = {c: u for c, (u, _) in {**CHANNELS, **CONTROL_CHANNELS}.items()} | {"t": "s"}

PHYSICAL_RANGE: dict[str, tuple[float, float]] = {
    "v": (0.0, 300.0), **{c: (0.0, 300.0) for c in WHEEL_SPEED_CHANNELS},
    "ax": (-50.0, 50.0), "ay": (-50.0, 50.0), "az": (-50.0, 50.0),
    "pitch_rate": (-10.0, 10.0), "roll_rate": (-10.0, 10.0), "yaw_rate": (-10.0, 10.0),
    **{c: (0.0, 30.0) for c in PRESSURE_CHANNELS},
    "f_brake": (0.0, 2000.0), "f_acc": (0.0, 2000.0), "steer": (-20.0, 20.0),
    **{c: (0.0, 3.0) for c in ACTION_CHANNELS},
}
"""Plausible values per channel (contract units); decoded samples outside are treated as invalid."""

SCENARIOS: tuple[str, ...] = (
    "high_adhesion_straight",
    "low_adhesion_straight",
    "split_friction_straight",
    "high_to_low_straight",
    "low_to_high_straight",
    "high_adhesion_curve",
    "split_friction_curve",
)
SPLITS: tuple[str, ...] = ("train", "val", "test")
MANIFEST_COLUMNS: tuple[str, ...] = (
    "episode_id", "source_file", "source_sha256", "vehicle", "scenario", "surface", "v0_kmh", "controller",
    "seed", "split", "campaign", "n_samples", "quality_flags",
)

# Reward coefficients (paper Appendix, "Hyper-parameters for Policy Optimization").
REWARD_BETAS: tuple[float, float, float] = (0.025, 0.5, 0.2)
SLIP_BAND: tuple[float, float] = (0.1, 0.2)
"""Slip band the reward favours: eta in [0.1, 0.2] is not penalised."""


def joint_action(u: np.ndarray) -> np.ndarray:
    """Per-wheel codes ``(..., 4)`` → joint action index ``u_fl + 4 u_fr + 16 u_rl + 64 u_rr`` (0..255)."""
    u = np.asarray(u, dtype=np.int64)
    return u[..., 0] + 4 * u[..., 1] + 16 * u[..., 2] + 64 * u[..., 3]


def split_joint_action(a: np.ndarray) -> np.ndarray:
    """Joint action index (0..255) → per-wheel codes ``(..., 4)``."""
    a = np.asarray(a, dtype=np.int64)
    return np.stack([(a >> (2 * i)) & 3 for i in range(len(WHEELS))], axis=-1)


def slip_ratio(v_kmh: np.ndarray, w_kmh: np.ndarray, v_eps_kmh: float = 1.0) -> np.ndarray:
    """Slip ratio ``eta_i = 1 - w_i / v`` per wheel (dimensionless); 0 where ``v <= v_eps_kmh``.

    ``v_kmh`` has shape ``(...)`` and ``w_kmh`` ``(..., 4)``; the result is not clipped (clip for reporting).
    """
    v = np.asarray(v_kmh, dtype=np.float64)[..., None]
    w = np.asarray(w_kmh, dtype=np.float64)
    moving = v > v_eps_kmh
    return np.where(moving, 1.0 - w / np.where(moving, v, 1.0), 0.0)


def expected_yaw_rate(v_kmh: np.ndarray, steer_rad: np.ndarray, steering_ratio: float, wheelbase_m: float
                      ) -> np.ndarray:
    """Kinematic yaw rate the driver asks for: ``(v/3.6) tan(steer/N_s) / L`` (rad/s)."""
    return (np.asarray(v_kmh) / KMH_PER_MS) * np.tan(np.asarray(steer_rad) / steering_ratio) / wheelbase_m


def reward_terms(v_kmh: np.ndarray, yaw_rate: np.ndarray, steer: np.ndarray, w_kmh: np.ndarray,
                 steering_ratio: float, wheelbase_m: float, betas: tuple[float, float, float] = REWARD_BETAS,
                 v_eps_kmh: float = 1.0, band: tuple[float, float] = SLIP_BAND) -> dict[str, np.ndarray]:
    """The paper's reward (eq. r_def) split into its three terms, all evaluated at t+1.

    Returns ``speed`` (−b1·v), ``yaw`` (−b2·|yaw_rate − yaw_rate_exp|), ``slip`` (−b3·#wheels outside the band)
    and ``total``. Inputs in contract units (km/h, rad/s, rad). ``band``: the slip band (the contract's
    ``SLIP_BAND``; the default profile trains with its own, ``policy.slip_band``).
    """
    b1, b2, b3 = betas
    eta = slip_ratio(v_kmh, w_kmh, v_eps_kmh)
    lo, hi = band
    outside = ((eta < lo) | (eta > hi)).sum(axis=-1)
    speed = -b1 * np.asarray(v_kmh, dtype=np.float64)
    yaw = -b2 * np.abs(np.asarray(yaw_rate) - expected_yaw_rate(v_kmh, steer, steering_ratio, wheelbase_m))
    slip = -b3 * outside.astype(np.float64)
    return {"speed": speed, "yaw": yaw, "slip": slip, "total": speed + yaw + slip}
