"""Surface worlds built from road materials (``dynamics.materials``, ``pipeline/dynamics/worlds.py``): a split
surface is the other recorded surfaces side by side, so its low side is the low runs' road."""

import pytest
import torch

from pipeline.config import load_params
from pipeline.dynamics.graph import PHYSICS_GRAPH
from pipeline.dynamics.model import DynamicsModel, ModelConfig
from pipeline.dynamics.stage_params import dynamics_config
from pipeline.dynamics.worlds import WorldTable, sides_of
from pipeline.schema import ConfigError

LABELS = ("high", "low", "split", "high", "split", "")
SPLIT = (("split", "high", "low"),)


def test_a_split_surface_is_its_two_materials_side_by_side():
    """With materials a split run's left side has the high runs' level and curve and its right side the low runs',
    whatever the parameters; a homogeneous surface is one material under both sides; an unlabelled run keeps
    levels of its own per side."""
    tab = WorldTable(6, "surface", LABELS, spread=0.1, materials=SPLIT)
    with torch.no_grad():
        tab.group_world.copy_(torch.randn(tab.group_world.shape, generator=torch.Generator().manual_seed(0)))
        tab.group_shape.copy_(torch.randn(tab.group_shape.shape, generator=torch.Generator().manual_seed(1)) * 0.3)
    road = tab._rows(torch.arange(6), torch.zeros(6, 2))  # (level, level, a, a, b, b) without the runs' deviations
    high, low, split, unlabelled = road[0], road[1], road[2], road[5]
    for left, right in ((0, 1), (2, 3), (4, 5)):  # level, a, b: the columns of the left and right side
        assert high[left] == high[right] and low[left] == low[right]  # one material under both sides
        assert split[left] == high[left] and split[right] == low[right]  # split: high left, low right
    assert high[0] != low[0] and unlabelled[0] != unlabelled[1]
    assert tab.group_world.shape == (4, 1)  # levels: high, low, the unlabelled run's two sides
    assert tab.group_shape.shape == (3, 1, 2)  # curves: high, low, the unlabelled runs' one
    assert sides_of(LABELS, 6, SPLIT)[0][2] == [0, 1]  # split's level slots: high's, low's


def test_without_materials_every_surface_and_side_has_its_own_road():
    tab = WorldTable(6, "surface", LABELS, spread=0.1)
    with torch.no_grad():
        tab.group_world.copy_(torch.randn(tab.group_world.shape, generator=torch.Generator().manual_seed(0)))
    road = tab._rows(torch.arange(6), torch.zeros(6, 2))
    assert road[2, 0] != road[0, 0] and road[2, 1] != road[1, 1] and road[0, 0] != road[0, 1]
    assert tab.group_world.shape == (4, 2)


def test_materials_save_load_and_need_surface_worlds():
    cfg = ModelConfig(h=4, hidden=8, fc=(8,), graph=PHYSICS_GRAPH, worlds=tuple("abcdef"), surfaces=LABELS,
                      world_mode="surface", materials=SPLIT)
    back = ModelConfig.from_json(cfg.to_json())
    assert back.materials == SPLIT and DynamicsModel(back).physics.group_world.shape == (4, 1)
    with pytest.raises(ValueError, match="need worlds: surface"):
        WorldTable(2, "run", materials=SPLIT)


@pytest.mark.parametrize("materials, worlds, message", [
    ({"split": ["high"]}, "surface", "is not a mapping of surface -> \\[left, right\\]"),
    ("split=high,low", "surface", "is not a mapping"),
    ({"split": ["high", "low"]}, "run", "set dynamics.worlds: surface"),
])
def test_bad_materials_are_one_line_errors(materials, worlds, message):
    params = load_params("params.yaml")
    params["dynamics"].update(graph="physics", worlds=worlds, materials=materials)
    with pytest.raises(ConfigError, match=message) as e:
        dynamics_config(params)
    assert "\n" not in str(e.value).strip()
    params["dynamics"].update(worlds="surface", materials={"split": ["high", "low"]})
    assert dynamics_config(params).road_materials() == SPLIT
