"""Helpers of the hostile log and output tests: a real braking run's frames from the project's own encoder, and
the SHA-256 of every file under a folder (to show nothing was lost or altered)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import can

from pipeline.canbus.encode import encode_run
from pipeline.sim.controllers import make_controller
from pipeline.sim.runner import run_episodes
from pipeline.sim.scenarios import make_episode


def braking_run(testcar) -> list[can.Message]:
    """The frames of one simulated stop from 30 km/h on the test car (one brake application to standstill)."""
    db, smap = testcar
    runs = run_episodes([make_episode("high_adhesion_straight", 30.0, seed=2, t_brake_s=0.5)],
                        make_controller("abs"))
    return encode_run(db, smap, runs.frames[0], runs.commands[0], int(runs.n_frames[0]),
                      {"master_pressure": runs.channel("pm")[0]}, start_time=1.7e9)


def hashes(root: Path) -> dict[str, str]:
    """``relative path -> SHA-256`` of every file under ``root`` (a file: just that one)."""
    files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
    return {str(p.relative_to(root.parent)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}
