"""``reinvbc control``: the bundle's policy as the car's onboard braking controller on a python-can bus.

Every 20 ms cycle: take the frames received since the last cycle (checked and decoded by
:class:`~pipeline.deploy.frames.LiveDecoder`), form the observation of the 18 contract channels (each the latest
accepted value: the zero-order hold the training data was decoded with), push it into the h-step window, run the
policy (with the heading error since the brake onset, integrated here from the received samples, when its export
takes it: a heading actor or a ``slip_yaw`` yaw guard), and send the HCU valve-command frame (codes, mode,
counter, checksum). The watchdog (:mod:`pipeline.deploy.watchdog`) decides per cycle between the policy and the
safe mode. Everything received and sent goes to a BLF log; mode changes and their reasons to
``<log>.events.json``; the cycle times to ``latency`` (s, frame-in to command-out of each cycle).

Before the first cycle the bundle is checked (``load_bundle``: every file hashed and intact, the export computing
what the bundle's weights compute) and traced to its registered version (``deploy/anchor.py``); a bundle that
cannot be traced is refused unless ``unverified`` (then a warning, and the summary says so).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import can
import numpy as np

from pipeline.canbus.build import decode_context
from pipeline.contract import DT_CONTROL, N_VALVE_CODES, OBS_CHANNELS, WHEELS, Valve
from pipeline.deploy.anchor import UntracedError, allow, trace
from pipeline.deploy.bundle import load_bundle
from pipeline.deploy.frames import MODE_ACTIVE, MODE_SAFE, CommandEncoder, LiveDecoder
from pipeline.deploy.watchdog import ACTIVE, Watchdog
from pipeline.fileio import temp_path, write_json
from pipeline.policy.act import HeadingIntegrator

STALE_CYCLES = 2  #: a channel whose latest accepted frame is older than this many cycles (+ 5 ms) is stale
SAFE_CODES = np.full(len(WHEELS), int(Valve.NO_CONTROL), dtype=np.int64)


class OnboardController:
    """The controller's state between cycles; ``cycle(now)`` runs one 20 ms cycle on ``bus``."""

    def __init__(self, bundle: str | Path, bus: can.BusABC, runtime: str = "onnx", log: str | Path | None = None,
                 recover_cycles: int | None = None, budget_s: float = DT_CONTROL, unverified: bool = False) -> None:
        """``recover_cycles`` (default: h, so that the policy gets control back on a window of fresh samples
        only, none of the values held during the fault); ``budget_s``: a cycle taking longer puts the next one
        in the safe mode; ``unverified``: run a bundle that cannot be traced to its registered version."""
        self.manifest, self.runtime = load_bundle(bundle, runtime)
        try:
            self.traced, self.unverified = trace(bundle, self.manifest), None
        except UntracedError as exc:
            self.traced, self.unverified = None, allow(exc, unverified)
        folder = Path(bundle)
        db, smap, _, _ = decode_context(str(folder / self.manifest["dbc"]), str(folder / self.manifest["signal_map"]))
        self.bus, self.h, self.budget_s = bus, int(self.manifest["h"]), budget_s
        self.decoder = LiveDecoder(db, smap, OBS_CHANNELS)
        self.encoder = CommandEncoder(db, smap)
        self.watchdog = Watchdog(recover_cycles or self.h)
        self.window: np.ndarray | None = None
        hp = self.manifest["inputs"].get("heading_params", {})
        self.heading = HeadingIntegrator(hp.get("steering_ratio", 15.5), hp.get("wheelbase_m", 2.68))
        self.psi: np.ndarray | None = None
        self.n = 0
        self.received = 0  #: frames taken off the bus (any identifier)
        self.overrun = False
        self.latency: list[float] = []
        self.modes: list[str] = []
        self.log_path = Path(log) if log else None
        self._writer = None
        if self.log_path:  # written under a hidden temp name, renamed when closed: never a partial log
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp_log = temp_path(self.log_path)
            self._writer = can.BLFWriter(str(self._tmp_log))

    def _log(self, msg: can.Message) -> None:
        """Into the BLF log, on the log's own channel 1 (python-can would read a number out of a bus name such as
        ``sil-3f2a9c41`` and BLF channels are 16-bit)."""
        if self._writer:
            msg.channel = None
            self._writer.on_message_received(msg)

    def _faults(self, now: float) -> list[str]:
        faults = self.decoder.take_faults()
        stale = np.flatnonzero(now - self.decoder.times > STALE_CYCLES * DT_CONTROL + 0.005)
        if len(stale):
            faults.append("stale: " + ", ".join(OBS_CHANNELS[i] for i in stale))
        implausible = np.flatnonzero(np.isnan(self.decoder.values) & np.isfinite(self.decoder.times))
        if len(implausible):
            faults.append("implausible: " + ", ".join(OBS_CHANNELS[i] for i in implausible))
        if self.overrun:
            faults.append("previous cycle overran its budget")
        return faults

    def cycle(self, now: float) -> can.Message:
        """Drain the bus, decide, send and return the command frame of the cycle at ``now`` (s, bus time)."""
        t0 = time.perf_counter()
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.decoder.feed(msg)
            self._log(msg)
            self.received += 1
        faults = self._faults(now)
        obs = self.decoder.values.astype(np.float32)
        if self.window is None and np.all(np.isfinite(obs)):
            self.window = np.repeat(obs[None], self.h, axis=0)
        elif self.window is not None:
            self.window = np.concatenate([self.window[1:], obs[None]])
        if self.window is not None and self.runtime.takes_heading and np.all(np.isfinite(obs)):
            self.psi = self.heading.update(obs[None])  # since the brake onset (from the first complete sample)
        codes = SAFE_CODES
        if self.window is None:
            faults.append("no complete observation yet")
        elif not np.all(np.isfinite(self.window)):
            faults.append("window not finite")
        elif not faults:
            logits = self.runtime.logits(self.window[None], self.psi)
            codes = logits.argmax(-1)[0].astype(np.int64)
            if not np.all(np.isfinite(logits)) or codes.min() < 0 or codes.max() >= N_VALVE_CODES:
                faults.append("policy output invalid")
        mode = self.watchdog.step(self.n, now, faults)
        if mode != ACTIVE:
            codes = SAFE_CODES
        frame = self.encoder.frame(codes, MODE_ACTIVE if mode == ACTIVE else MODE_SAFE, now)
        self.bus.send(frame)
        self._log(frame)
        took = time.perf_counter() - t0
        self.overrun = took > self.budget_s
        self.latency.append(took)
        self.modes.append(mode)
        self.n += 1
        return frame

    def run(self, duration_s: float | None = None, clock=time.monotonic, stop=None) -> None:
        """Real time: one cycle every 20 ms of ``clock`` until ``duration_s`` or ``stop.is_set()``."""
        start = clock()
        k = 0
        while (duration_s is None or k * DT_CONTROL < duration_s) and not (stop and stop.is_set()):
            wait = start + k * DT_CONTROL - clock()
            if wait > 0:
                time.sleep(wait)
            self.cycle(time.time())
            k += 1

    def close(self) -> dict:
        """Finish the logs (atomically) and return a summary: the bundle's registered version (or why it is
        unverified), frames received, cycles, cycles per mode, transitions, latency p50/p99 (ms)."""
        summary = {"bundle": {"registered": self.traced, "unverified": self.unverified},
                   "frames_received": self.received, "cycles": self.n, "active_cycles": self.modes.count(ACTIVE),
                   "safe_mode_cycles": self.n - self.modes.count(ACTIVE), "events": self.watchdog.events,
                   "latency_p50_ms": float(np.percentile(self.latency, 50) * 1e3) if self.latency else None,
                   "latency_p99_ms": float(np.percentile(self.latency, 99) * 1e3) if self.latency else None}
        if self._writer:
            self._writer.stop()
            os.replace(self._tmp_log, self.log_path)
            self._writer = None
            write_json(self.log_path.with_name(self.log_path.name + ".events.json"), summary)
        return summary
