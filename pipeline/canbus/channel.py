"""Where one canonical channel comes from, and the conversion from the DBC signal's physical value to it.

``signals`` (more than one) are summed before the conversion: a coarse angle plus its fine fraction; the encoder
splits a value back, the first signals taking whole multiples of their DBC resolution. ``sign`` (optional) takes
the sign from another signal of the same message; ``invert: true`` flips it (a sensor axis pointing the other way);
``factor``/``offset`` apply after the unit conversion (:mod:`pipeline.canbus.units`)::

    channel = sign * (sum of the signals' physical values) * k_unit * factor * (-1 if invert) + offset
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pipeline.canbus.units import to_contract
from pipeline.schema import param

SIGN_KEYS = {"sign_signal": "sign.signal", "sign_negative_when": "sign.negative_when"}  #: fields -> a map's keys


@dataclass(frozen=True)
class ChannelSource:
    """Where one canonical channel comes from."""

    channel: str
    message: str
    signals: tuple[str, ...]  #: one signal, or several of the same message whose physical values are summed
    unit: str
    factor: float = 1.0
    offset: float = 0.0  #: added last, in the channel's unit (e.g. -9.80665 m/s^2 for a raw IMU's az)
    sign_signal: str | None = None
    sign_negative_when: int = param(1, ge=0, le=1)  #: the sign signal's value that means negative
    invert: bool = False  #: the sensor's axis points the other way: the channel is the value times -1

    @property
    def signal(self) -> str:
        """The signal's name (the names joined with ``+`` for a combined channel; for messages, not look-ups)."""
        return "+".join(self.signals)

    @cached_property
    def scale(self) -> float:
        """Multiplier from the signal's physical value to the channel's unit, factor included."""
        return to_contract(self.unit, self.channel) * self.factor * (-1.0 if self.invert else 1.0)

    def to_channel(self, value: float | np.ndarray, sign_value: float | np.ndarray | None = None) -> np.ndarray:
        """Channel values (contract unit) from the signal's physical values (their sum for a combined channel)
        and the sign signal's values."""
        v = np.asarray(value, dtype=np.float64) * self.scale
        if sign_value is not None:
            v = np.where(np.asarray(sign_value) == self.sign_negative_when, -v, v)
        return v + self.offset

    def from_channel(self, x: float) -> tuple[float, int | None]:
        """Signal physical value (and sign signal value, if any) that encodes channel value ``x``."""
        y = (x - self.offset) / self.scale
        if self.sign_signal is None:
            return y, None
        return abs(y), self.sign_negative_when if y < 0 else 1 - self.sign_negative_when

    def split(self, y: float, steps: tuple[float, ...]) -> list[float]:
        """Physical values of :attr:`signals` that sum to ``y``: each but the last takes the multiple of its DBC
        resolution (``steps``) nearest to what is left, the last takes the rest (a coarse angle and its fraction)."""
        parts = []
        for step in steps[:-1]:
            parts.append(round(y / step) * step)
            y -= parts[-1]
        return [*parts, y]
