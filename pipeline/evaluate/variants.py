"""Versions of the simulated car, rig and track that an evaluation runs the same tests on.

Two play the paper's test platforms (Table ``sim_real_diff``): ``hil_rig`` — the hardware-in-the-loop rig, whose
low-friction surface is ideal smooth ice and whose high-friction surface is concrete, with the rig's cleaner
(half-noise) simulated sensors — and ``test_track``, the proving ground (wet basalt, asphalt, the car's own
sensors). The others perturb the test car one factor at a time for the robustness sweep (beyond the paper):
payload, tyre-road friction, extra sensor latency and sensor noise.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from pipeline.sim.scenarios import HIL_RIG, TEST_TRACK, EpisodeSpec, Track
from pipeline.sim.sensors import SensorParams
from pipeline.sim.simulator import SimConfig


@dataclass(frozen=True)
class Variant:
    """One version of the car and its surroundings; the defaults are the test car on the test track."""

    name: str
    track: Track = TEST_TRACK
    mass_offset_kg: float = 0.0  #: payload on top of the curb weight (kg)
    mu_scale: float = 1.0  #: multiplies every surface's friction curve
    extra_delay_s: float = 0.0  #: added to every sensor's latency (s)
    noise_scale: float = 1.0  #: multiplies every sensor's noise std

    def sim_config(self) -> SimConfig:
        """The simulator configuration of this variant."""
        return SimConfig(sensors=SensorParams(noise_scale=self.noise_scale, extra_delay=self.extra_delay_s),
                         mass_offset_kg=self.mass_offset_kg)

    def apply(self, spec: EpisodeSpec) -> EpisodeSpec:
        """``spec`` with this variant's friction scale (the track is applied when the episode is made)."""
        return replace(spec, mu_scale=spec.mu_scale * self.mu_scale)


TEST_TRACK_VARIANT = Variant("test_track")
HIL_RIG_VARIANT = Variant("hil_rig", track=HIL_RIG, noise_scale=0.5)
PLATFORMS = {v.name: v for v in (HIL_RIG_VARIANT, TEST_TRACK_VARIANT)}

ROBUSTNESS: tuple[Variant, ...] = (
    Variant("nominal"),
    Variant("mass_plus_300kg", mass_offset_kg=300.0),
    Variant("mu_minus_15pct", mu_scale=0.85),
    Variant("mu_plus_15pct", mu_scale=1.15),
    Variant("delay_20ms", extra_delay_s=0.020),
    Variant("delay_40ms", extra_delay_s=0.040),
    Variant("noise_x2", noise_scale=2.0),
)
"""The robustness sweep: each factor alone, the nominal car first (sensor delay 0 ms = nominal)."""


def on_platform(variant: Variant, base: Variant) -> Variant:
    """``variant``'s change applied to ``base`` (the platform the evaluation runs on): its track and sensor noise
    stay, the variant's factor is added."""
    return replace(variant, track=base.track, noise_scale=base.noise_scale * variant.noise_scale,
                   mass_offset_kg=base.mass_offset_kg + variant.mass_offset_kg,
                   mu_scale=base.mu_scale * variant.mu_scale, extra_delay_s=base.extra_delay_s + variant.extra_delay_s)


def platform(track_name: str) -> Variant:
    """The platform variant for ``evaluate.track`` (``test_track`` or ``hil_rig``)."""
    try:
        return PLATFORMS[track_name]
    except KeyError:
        raise KeyError(f"unknown track {track_name!r}; known: {', '.join(PLATFORMS)}") from None
