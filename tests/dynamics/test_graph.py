import pytest

from pipeline.contract import DYNAMIC_CHANNELS
from pipeline.dynamics.graph import GRAPH, Node, draw, topological_order


def test_graph_covers_every_dynamic_variable_once_in_causal_order():
    order = topological_order()
    assert [n.name for n in order] == ["pressure", "wheel", "body", "speed"]
    assert sorted(v for n in GRAPH for v in n.predicts) == sorted(DYNAMIC_CHANNELS)
    assert [n.name for n in GRAPH if n.action] == ["pressure"]  # the valves act on pressures alone


def test_bad_graphs_are_rejected():
    p, w, b, s = GRAPH
    cyc = (Node(p.name, p.predicts, p.history, ("v",), True), w, b, s)  # pressure would need speed at t+1
    with pytest.raises(ValueError, match="cycle"):
        topological_order(cyc)
    with pytest.raises(ValueError, match="predicted by both"):
        topological_order((p, Node("w2", ("p_fl",), (), ()), w, b, s))
    with pytest.raises(ValueError, match="no module predicts"):
        topological_order((p, w, b))


def test_graph_figure(tmp_path):
    draw(str(tmp_path / "g.png"))
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"
