"""Decode one raw CAN log into episodes on the 50 Hz grid, through the quality gate.

read frames → time order → per mapped message: length, checksum, counter, gap checks and vectorised decode →
channel samples (unit, sign, plausibility) → verdict → causal resampling → brake applications → episodes.
Pure apart from reading the log: the caller decides where episodes go.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from cantools.database.can import Database, Message

from pipeline.canbus.dbc import cycle_time_s
from pipeline.canbus.e2e import checksum_byte, crc8_j1850_rows
from pipeline.canbus.quality import Finding, QualityLimits, QualityReport
from pipeline.canbus.reader import EXT_FLAG, read_frames
from pipeline.canbus.resample import GRID_DT, Application, brake_applications, grid, hold
from pipeline.canbus.signalmap import SignalMap
from pipeline.canbus.vdecode import MessageDecoder
from pipeline.contract import ACTION_CHANNELS, OBS_CHANNELS, PHYSICAL_RANGE

BUS_SILENCE_S = 1.0  #: the whole bus quiet this long is a logger pause (noted; held values expire anyway)


@dataclass(frozen=True)
class DecodeParams:
    """Segmentation and gate settings of the decode stage."""

    pre_roll_s: float = 0.5
    post_roll_s: float = 0.2
    brake_on_n: float = 30.0
    brake_off_n: float = 15.0
    v_eps_kmh: float = 1.0
    limits: QualityLimits = field(default_factory=QualityLimits)


@dataclass
class LogResult:
    """A decoded log: its quality report and its episodes (grid columns ``name -> array`` with their brake
    application; ``t`` first, then contract order)."""

    report: QualityReport
    episodes: list[tuple[Application, dict[str, np.ndarray]]] = field(default_factory=list)
    t0: float = 0.0  #: absolute time of grid index 0 (s)
    partial_applications: int = 0
    dropped: list[str] = field(default_factory=list)


def _key(msg: Message) -> int:
    return msg.frame_id | EXT_FLAG if msg.is_extended_frame else msg.frame_id


def _first(mask: np.ndarray, rows: np.ndarray, t: np.ndarray) -> tuple[int | None, float | None]:
    hit = np.flatnonzero(mask)
    if not hit.size:
        return None, None
    return int(rows[hit[0]]), float(t[rows[hit[0]]] - t[0])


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
    rep.notes += rr.notes
    if rr.truncated:
        where = f" at byte {rr.byte_position}" if rr.byte_position is not None else ""
        msg = f"read stopped early after {rr.frames_read} frames{where}: {rr.error}"
        (rep.notes if rr.frames_read else rep.fatal).append(msg)
    if len(frames.t) == 0:
        rep.fatal.append(rep.fatal.pop() if rep.fatal else "no data frames in the log")
        return res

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

    known = {_key(m): m for m in db.messages}
    by_key = np.argsort(frames.key, kind="stable")  # one pass: frames grouped by ID, read order kept inside
    uniq, first, count = np.unique(frames.key[by_key], return_index=True, return_counts=True)
    rows_of = {int(k): by_key[i: i + n] for k, i, n in zip(uniq, first, count, strict=True)}
    rep.counts["unknown_id_frames"] = int(sum(n for k, n in zip(uniq, count, strict=True) if int(k) not in known))

    samples: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
    for name in sorted(set(smap.messages()) | set(smap.integrity)):
        msg = db.get_message_by_name(name)
        rows = rows_of.get(_key(msg), np.array([], dtype=np.int64))
        rows = rows[np.argsort(t[rows], kind="stable")]
        period = cycle_time_s(msg, default_s=0.01)
        good = frames.length[rows] == msg.length
        rep.add(Finding("length mismatch", name, int((~good).sum()), len(rows), *_first(~good, rows, t)),
                lim.max_dlc_error_rate)
        rows = rows[good]
        if not len(rows):
            continue
        data = frames.data[rows, : msg.length]
        channel_srcs = [s for s in smap.channels.values() if s.message == name]
        wanted = [s.signal for s in channel_srcs] + [s.sign_signal for s in channel_srcs if s.sign_signal]
        integ = smap.integrity.get(name)
        if integ:
            wanted += [x for x in (integ.counter, integ.checksum) if x]
        dec = MessageDecoder(msg, wanted).decode(data)
        ok = np.ones(len(rows), dtype=bool)
        if integ and integ.checksum:
            ci = checksum_byte(msg.get_signal_by_name(integ.checksum))
            covered = np.concatenate([np.delete(data, ci, axis=1),
                                      np.full((len(rows), 1), msg.frame_id & 0xFF, dtype=np.uint8)], axis=1)
            ok = crc8_j1850_rows(covered) == data[:, ci]
            rep.add(Finding("checksum errors", name, int((~ok).sum()), len(rows), *_first(~ok, rows, t)),
                    lim.max_checksum_error_rate)
        if integ and integ.counter:
            ctr = dec[integ.counter][ok]
            bad = np.zeros(len(ctr), dtype=bool)
            bad[1:] = (np.diff(ctr) % 16) != 1
            rep.add(Finding("counter errors", name, int(bad.sum()), max(len(ctr) - 1, 1),
                            *_first(bad, rows[ok], t)), lim.max_counter_error_rate)
        ts = t[rows][ok]
        gaps = np.diff(ts) > lim.max_gap_periods * period + 1e-6
        rep.add(Finding(f"gaps > {lim.max_gap_periods} periods", name, int(gaps.sum()), max(len(ts) - 1, 1),
                        *_first(np.concatenate([[False], gaps]), rows[ok], t)), None)
        for src in channel_srcs:
            sign = dec[src.sign_signal][ok] if src.sign_signal else None
            vals = src.to_channel(dec[src.signal][ok], sign)
            lo, hi = PHYSICAL_RANGE[src.channel]
            bad = ~np.isfinite(vals) | (vals < lo) | (vals > hi)
            rep.add(Finding("implausible values", src.channel, int(bad.sum()), len(vals),
                            *_first(bad, rows[ok], t)), lim.max_out_of_range_rate)
            samples[src.channel] = (ts[~bad], vals[~bad], period)

    missing = [c for c in smap.channels if c not in samples or not len(samples[c][0])]
    for c in missing:
        src = smap.channels[c]
        rep.fatal.append(f"required channel {c} missing (no valid {src.message}.{src.signal})")
    if rep.fatal:
        return res

    # Grid: anchored just before the first valve command, so each command frame opens its own grid step.
    ctrl_ts = [samples[c][0] for c in ACTION_CHANNELS if c in samples]
    t_first = min(s[0][0] for s in samples.values())
    t_last = max(s[0][-1] for s in samples.values())
    anchor = (ctrl_ts[0][0] - 0.001) if ctrl_ts else t_first
    anchor -= GRID_DT * np.floor((anchor - t_first) / GRID_DT)
    g = grid(anchor, t_last)
    res.t0 = float(anchor)
    cols: dict[str, np.ndarray] = {}
    for c in [*OBS_CHANNELS, *ACTION_CHANNELS]:
        if c not in samples:
            continue
        ts, vals, period = samples[c]
        max_age = lim.max_gap_periods * period
        cols[c] = hold(ts, vals, g + GRID_DT, max_age, before=True) if c in ACTION_CHANNELS \
            else hold(ts, vals, g, max_age)
    apps, res.partial_applications = brake_applications(
        cols["f_brake"], cols["v"], on_n=prm.brake_on_n, off_n=prm.brake_off_n, v_eps_kmh=prm.v_eps_kmh,
        pre_roll=round(prm.pre_roll_s / GRID_DT), post_roll=round(prm.post_roll_s / GRID_DT))
    rep.counts["brake_applications"] = len(apps) + res.partial_applications
    for a in apps:
        sl = slice(a.start, a.end)
        nan_cols = [c for c in cols if np.isnan(cols[c][sl]).any()]
        if nan_cols:
            first = min(int(np.flatnonzero(np.isnan(cols[c][sl]))[0]) for c in nan_cols)
            res.dropped.append(f"application at t={g[a.onset] - g[0]:.2f} s: gap in {', '.join(nan_cols)} at "
                               f"t={g[a.start + first] - g[0]:.2f} s")
            continue
        table = {"t": np.arange(a.end - a.start) * GRID_DT}
        table |= {c: cols[c][sl].astype(np.float32) for c in OBS_CHANNELS if c in cols}
        table |= {c: cols[c][sl].astype(np.int8) for c in ACTION_CHANNELS if c in cols}
        res.episodes.append((a, table))
    if res.partial_applications:
        rep.notes.append(f"{res.partial_applications} brake application(s) did not reach standstill")
    rep.notes += res.dropped
    rep.counts["episodes"] = len(res.episodes)
    return res


def episode_meta(res: LogResult, j: int) -> dict[str, Any]:
    """Grid facts of episode ``j``: absolute start time, onset offset, length."""
    a, cols = res.episodes[j]
    return {"t0_epoch": res.t0 + a.start * GRID_DT, "onset_s": (a.onset - a.start) * GRID_DT,
            "stop_s": (a.stop - a.start) * GRID_DT, "n_samples": len(cols["t"])}
