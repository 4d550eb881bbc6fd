"""The static registry names (for the command line) equal the simulator's registries, in order."""

from pipeline.names import CONTROLLER_NAMES, SCENARIO_NAMES, TRACK_NAMES
from pipeline.sim.campaign import TRACKS
from pipeline.sim.controllers import CONTROLLERS
from pipeline.sim.scenarios import CATALOGUE


def test_track_names_are_the_tracks():
    assert tuple(TRACKS) == TRACK_NAMES


def test_controller_names_are_the_controllers():
    assert tuple(CONTROLLERS) == CONTROLLER_NAMES


def test_scenario_names_are_the_catalogue():
    assert tuple(CATALOGUE) == SCENARIO_NAMES
