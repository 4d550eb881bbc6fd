"""Decode one raw CAN log into episodes on the 50 Hz grid, through the quality gate.

read frames → time order → per mapped message: length, checksum, counter, gap checks and vectorised decode →
channel samples (unit, sign, plausibility) → verdict → causal resampling → episodes: brake applications to
standstill (``decode.segment: applications``) or the whole log's gap-free segments (``whole``), see
:mod:`pipeline.canbus.cut`. Pure apart from reading the log: the caller decides where episodes go.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from cantools.database.can import Database

from pipeline.canbus.axes import az_convention_note
from pipeline.canbus.clock import log_clock
from pipeline.canbus.cut import cut_episodes
from pipeline.canbus.e2e import Protection, counter_jumps
from pipeline.canbus.period import message_period
from pipeline.canbus.quality import Finding, QualityLimits, QualityReport
from pipeline.canbus.reader import ReadReport, frame_key, read_frames
from pipeline.canbus.resample import GRID_DT, Application, grid, hold
from pipeline.canbus.signalmap import SEGMENTATION_CHANNELS, SignalMap
from pipeline.canbus.vdecode import MessageDecoder
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS, PHYSICAL_RANGE
from pipeline.schema import param

BUS_SILENCE_S = 1.0  #: the whole bus quiet this long is a logger pause (noted; held values expire anyway)
SEGMENT_MODES = ("applications", "whole")


@dataclass(frozen=True)
class DecodeParams:
    """Segmentation and gate settings of the decode stage (``segment``: ``applications`` cuts brake
    applications to standstill, ``whole`` the log as gap-free segments of at least ``min_segment_s``)."""

    pre_roll_s: float = param(0.5, ge=0.0)  #: s of grid kept before brake onset
    post_roll_s: float = param(0.2, ge=0.0)  #: s kept after standstill
    brake_on_n: float = param(30.0, gt=0.0)  #: N
    brake_off_n: float = param(15.0, ge=0.0)  #: N (at most ``brake_on_n``)
    v_eps_kmh: float = param(1.0, gt=0.0)  #: standstill below (km/h)
    segment: str = param("applications", choices=SEGMENT_MODES)
    min_segment_s: float = param(1.0, gt=0.0)  #: s
    #: ms after each valve command frame where its grid instant sits (``resample.py``): -1 puts the instant just
    #: before the frame (what a controller reading the bus would see); 9 lets the frames with the samples the
    #: command was decided from arrive (the test car sends them within 6 ms of it, its 10 ms samples' next
    #: frames 10 ms later)
    grid_offset_ms: float = param(9.0, gt=-20.0, lt=20.0)
    limits: QualityLimits = field(default_factory=QualityLimits)

    def __post_init__(self) -> None:
        if self.segment not in SEGMENT_MODES:
            raise ValueError(f"decode.segment must be one of {', '.join(SEGMENT_MODES)}, not {self.segment!r}")

    @property
    def required_channels(self) -> tuple[str, ...]:
        """Channels the signal map must provide: v and f_brake to find brake applications; none for ``whole``."""
        return SEGMENTATION_CHANNELS if self.segment == "applications" else ()


@dataclass
class LogResult:
    """A decoded log: its quality report and its episodes (grid columns ``name -> array`` with their brake
    application; ``t`` first, then contract order)."""

    report: QualityReport
    episodes: list[tuple[Application, dict[str, np.ndarray]]] = field(default_factory=list)
    #: log-clock time (s) of grid index 0, the first row of the whole log's grid (not of an episode: an episode's
    #: first row, the manifest's ``t0_log_s``, is ``grid_t0_s + start * GRID_DT``, see :func:`episode_meta`)
    grid_t0_s: float = 0.0
    epoch_of_zero: float | None = None  #: epoch (s) of log time 0; None when the logger wrote no absolute time
    t0_source: str = ""  #: where ``epoch_of_zero`` came from, or why there is none (``pipeline.canbus.clock``)
    partial_applications: int = 0
    dropped: list[str] = field(default_factory=list)


def _first(mask: np.ndarray, rows: np.ndarray, t: np.ndarray) -> tuple[int | None, float | None]:
    hit = np.flatnonzero(mask)
    if not hit.size:
        return None, None
    return int(rows[hit[0]]), float(t[rows[hit[0]]] - t[0])


def _read_findings(rep: QualityReport, rr: ReadReport, n_frames: int, lim: QualityLimits) -> None:
    """What the reader found, into the report: a read that stopped early (a warning with frames, else fatal), an
    unfinalised BLF header, skipped lines, error and remote frames above ``lim.warn_error_frame_rate``."""
    rep.notes += rr.notes
    if rr.cut_frames is not None:
        rep.counts["cut_frames"] = rr.cut_frames
    if rr.unfinalised:
        rep.incomplete.append(rr.unfinalised)
    if rr.truncated:
        where = f" at byte {rr.byte_position}" if rr.byte_position is not None else ""
        msg = f"read stopped early after {rr.frames_read} frames{where}: {rr.error}"
        (rep.incomplete if rr.frames_read else rep.fatal).append(msg)
    if rr.bad.count:
        rep.counts["bad_lines"] = rr.bad.count
        if n_frames:
            rep.notes.append(rr.bad.text())
    total = n_frames + rr.n_error_frames + rr.n_remote_frames
    for kind, n in (("error frames", rr.n_error_frames), ("remote frames", rr.n_remote_frames)):
        if total and n / total > lim.warn_error_frame_rate:
            rep.findings.append(Finding(kind, "log", n, total))


def decode_log(path: str | Path, db: Database, smap: SignalMap, prm: DecodeParams | None = None) -> LogResult:
    """Decode ``path`` with ``db`` and ``smap``; never raises on bad data (it quarantines instead)."""
    prm = prm or DecodeParams()
    lim = prm.limits
    path = Path(path)
    rep = QualityReport(path.name)
    res = LogResult(rep)
    frames, rr = read_frames(path)
    rep.counts.update(frames=len(frames.t), error_frames=rr.n_error_frames, remote_frames=rr.n_remote_frames,
                      fd_frames=rr.n_fd_frames, extended_frames=rr.n_extended)
    _read_findings(rep, rr, len(frames.t), lim)
    if len(frames.t) == 0:
        bad = f": {rr.bad.text()}" if rr.bad.count else ""
        rep.fatal.append(rep.fatal.pop() if rep.fatal else f"no data frames in the log{bad}")
        return res
    res.epoch_of_zero, res.t0_source = log_clock(path, float(frames.t.min()))

    t = frames.t
    back = np.diff(t)
    if back.size and back.min() < 0:
        worst = int(np.argmin(back))
        f = Finding("time going backwards", "log", int((back < 0).sum()), len(back), worst + 1,
                    float(t[worst + 1] - t[0]))
        rep.add(f, None)
        if -back.min() > lim.max_backwards_s:
            rep.fatal.append(f"time goes backwards by {-back.min():.3f} s at frame {worst + 1}")
            return res
    t_sorted = np.sort(t)
    silence = np.flatnonzero(np.diff(t_sorted) > BUS_SILENCE_S)
    if silence.size:
        rep.notes.append(f"bus silent for > {BUS_SILENCE_S:.0f} s {silence.size} time(s), first at "
                         f"t={t_sorted[silence[0]] - t_sorted[0]:.3f} s")

    known = {frame_key(m.frame_id, m.is_extended_frame): m for m in db.messages}
    by_key = np.argsort(frames.key, kind="stable")  # one pass: frames grouped by ID, read order kept inside
    uniq, first, count = np.unique(frames.key[by_key], return_index=True, return_counts=True)
    rows_of = {int(k): by_key[i: i + n] for k, i, n in zip(uniq, first, count, strict=True)}
    rep.counts["unknown_id_frames"] = int(sum(n for k, n in zip(uniq, count, strict=True) if int(k) not in known))

    samples: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
    for name in sorted(set(smap.messages()) | set(smap.integrity)):
        msg = db.get_message_by_name(name)
        rows = rows_of.get(frame_key(msg.frame_id, msg.is_extended_frame), np.array([], dtype=np.int64))
        rows = rows[np.argsort(t[rows], kind="stable")]
        good = frames.length[rows] == msg.length
        rep.add(Finding("length mismatch", name, int((~good).sum()), len(rows), *_first(~good, rows, t)),
                lim.max_dlc_error_rate)
        rows = rows[good]
        if not len(rows):
            continue
        data = frames.data[rows, : msg.length]
        channel_srcs = [s for s in smap.channels.values() if s.message == name]
        wanted = [n for s in channel_srcs for n in s.signals] + [s.sign_signal for s in channel_srcs if s.sign_signal]
        dec = MessageDecoder(msg, wanted).decode(data)
        integ = smap.integrity.get(name)
        prot = Protection(msg, integ) if integ else None
        ok = prot.verify(data) if prot else np.ones(len(rows), dtype=bool)
        if integ and integ.checksum:
            rep.add(Finding("checksum errors", name, int((~ok).sum()), len(rows), *_first(~ok, rows, t)),
                    lim.max_checksum_error_rate)
        if integ and integ.counter:
            bad = counter_jumps(prot.counters(data[ok]), prot.modulo)
            rep.add(Finding("counter errors", name, int(bad.sum()), max(len(bad) - 1, 1),
                            *_first(bad, rows[ok], t)), lim.max_counter_error_rate)
        ts = t[rows][ok]
        per = message_period(msg, t[rows], smap.periods_ms.get(name))
        period, rep.periods[name] = per.seconds, per.as_dict()
        rep.notes += [x for x in (per.note(name),) if x]
        gaps = np.diff(ts) > lim.max_gap_periods * period + 1e-6
        rep.add(Finding(f"gaps > {lim.max_gap_periods} periods", name, int(gaps.sum()), max(len(ts) - 1, 1),
                        *_first(np.concatenate([[False], gaps]), rows[ok], t)), None)
        for src in channel_srcs:
            sign = dec[src.sign_signal][ok] if src.sign_signal else None
            vals = src.to_channel(sum(dec[n][ok] for n in src.signals), sign)
            lo, hi = PHYSICAL_RANGE[src.channel]
            bad = ~np.isfinite(vals) | (vals < lo) | (vals > hi)
            rep.add(Finding("implausible values", src.channel, int(bad.sum()), len(vals),
                            *_first(bad, rows[ok], t)), lim.max_out_of_range_rate)
            samples[src.channel] = (ts[~bad], vals[~bad], period)

    missing = [c for c in smap.channels if c not in samples or not len(samples[c][0])]
    for c in missing:
        src = smap.channels[c]
        rep.fatal.append(f"required channel {c} missing (no valid {src.message}.{src.signal})")
    if not smap.channels:
        rep.fatal.append("the signal map maps no channel")
    if rep.fatal:
        return res

    # Grid: each instant grid_offset_ms after a valve command frame (anchored on the first), its row's code that
    # frame's command (the latest sent before the instant's half-step around the frame: robust to bus jitter).
    ctrl_ts = [samples[c][0] for c in ACTION_CHANNELS if c in samples]
    t_first = min(s[0][0] for s in samples.values())
    t_last = max(s[0][-1] for s in samples.values())
    offset = prm.grid_offset_ms / 1000.0
    anchor = (ctrl_ts[0][0] + offset) if ctrl_ts else t_first
    anchor -= GRID_DT * np.floor((anchor - t_first) / GRID_DT)
    g = grid(anchor, t_last)
    res.grid_t0_s = float(anchor)
    cols: dict[str, np.ndarray] = {}
    for c in [*OBS_CHANNELS, *ACTION_CHANNELS]:
        if c not in samples:
            continue
        ts, vals, period = samples[c]
        max_age = lim.max_gap_periods * period
        cols[c] = hold(ts, vals, g - offset + GRID_DT / 2, max_age, before=True) \
            if c in ACTION_CHANNELS else hold(ts, vals, g, max_age)
    rep.notes += [x for x in (az_convention_note(cols, prm.v_eps_kmh),) if x]
    cut = cut_episodes(cols, prm)
    res.episodes, res.partial_applications, res.dropped = cut.episodes, cut.partial, cut.dropped
    rep.counts["segments" if prm.segment == "whole" else "brake_applications"] = cut.found + cut.partial
    if prm.segment == "applications":
        rep.counts["standing_presses"] = cut.standing
    rep.no_episode = cut.no_episode
    if res.partial_applications:
        rep.notes.append(f"{res.partial_applications} brake application(s) did not reach standstill")
    rep.notes += res.dropped
    rep.counts["episodes"] = len(res.episodes)
    return res


def episode_meta(res: LogResult, j: int) -> dict[str, Any]:
    """Grid facts of episode ``j``: its kind, the time of its first row on the log's clock (``t0_log_s``, s:
    the log grid's ``grid_t0_s`` plus the episode's start) and as epoch seconds (``t0_epoch``, NaN when the log
    has no absolute time; ``t0_source`` says which), onset and stop offsets from that row (s), length."""
    a, cols = res.episodes[j]
    t0 = res.grid_t0_s + a.start * GRID_DT
    epoch = float("nan") if res.epoch_of_zero is None else res.epoch_of_zero + t0
    return {"kind": a.kind, "t0_log_s": t0, "t0_epoch": epoch, "t0_source": res.t0_source,
            "onset_s": (a.onset - a.start) * GRID_DT, "stop_s": (a.stop - a.start) * GRID_DT,
            "n_samples": len(cols["t"])}
