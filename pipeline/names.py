"""Names of the simulator's registries, importable without the simulator (which loads numba).

The command line's ``choices`` and its ``--help`` need only these names; the registries themselves
(``pipeline.sim.campaign.TRACKS``, ``pipeline.sim.controllers.CONTROLLERS``, ``pipeline.sim.scenarios.CATALOGUE``)
are imported when a command runs. ``tests/test_names.py`` keeps both equal.
"""

from __future__ import annotations

from pipeline.contract import SCENARIOS

TRACK_NAMES: tuple[str, ...] = ("test_track", "hil_rig")
"""Keys of ``pipeline.sim.campaign.TRACKS``."""
CONTROLLER_NAMES: tuple[str, ...] = ("no_control", "rule", "random", "random_hold", "random_hold_all", "abs")
"""Keys of ``pipeline.sim.controllers.CONTROLLERS``."""
SCENARIO_NAMES: tuple[str, ...] = SCENARIOS
"""Keys of ``pipeline.sim.scenarios.CATALOGUE`` (the data contract's scenario names)."""
