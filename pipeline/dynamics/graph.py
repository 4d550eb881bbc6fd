"""The causal graph of the dynamics model, declared once as data (paper, "Vehicle Dynamics Model Learning").

Four modules predict the dynamic variables at t+1. Each sees only its parents: the history (the stacked
observations of its parent channels) and, at t+1, what the driver does (from the data) and what modules earlier
in the topological order predicted. The valve command acts on the pressure module alone: pressures drive wheel
speeds, both drive the body's accelerations and rates, and those drive the vehicle speed.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.contract import DYNAMIC_CHANNELS, OPERATIONAL_CHANNELS, PRESSURE_CHANNELS, WHEEL_SPEED_CHANNELS

BODY = ("ax", "ay", "az", "pitch_rate", "roll_rate", "yaw_rate")
PHYSICS_PREDICTS = (*WHEEL_SPEED_CHANNELS, "v", "ax", "yaw_rate")  #: the chassis node's outputs (``physics.py``)
PLANAR_PREDICTS = (*PHYSICS_PREDICTS, "ay")  #: in the plane (``dynamics.planar``) the chassis predicts ``ay`` too


@dataclass(frozen=True)
class Node:
    """One module: what it predicts, its history parents, its parents at t+1, whether it sees the action, and
    which of the braking car's equations computes it (``physics.py``), if not a GRU."""

    name: str
    predicts: tuple[str, ...]
    history: tuple[str, ...]
    next_inputs: tuple[str, ...]
    action: bool = False
    physics: str = ""  #: ``physics.EQUATIONS`` name ("hydraulics", "chassis") of the equations instead of a GRU


GRAPH: tuple[Node, ...] = (
    Node("pressure", PRESSURE_CHANNELS, (*PRESSURE_CHANNELS, "f_brake"), ("f_brake",), action=True),
    Node("wheel", WHEEL_SPEED_CHANNELS, (*WHEEL_SPEED_CHANNELS, "v", *PRESSURE_CHANNELS, "ax"),
         PRESSURE_CHANNELS),
    Node("body", BODY, (*BODY, "v", *WHEEL_SPEED_CHANNELS, *PRESSURE_CHANNELS, "steer"),
         (*WHEEL_SPEED_CHANNELS, *PRESSURE_CHANNELS, "steer")),
    Node("speed", ("v",), ("v", "ax", *WHEEL_SPEED_CHANNELS), ("ax", *WHEEL_SPEED_CHANNELS)),
)


#: ``dynamics.graph: physics``: the pressure, wheel and speed modules (and ``ax``, the yaw rate) replaced by the
#: braking car's equations with fitted gains and per-run friction (``physics.py``); the rest of the body a GRU
PHYSICS_GRAPH: tuple[Node, ...] = (
    Node("hydraulics", PRESSURE_CHANNELS, (), ("f_brake",), action=True, physics="hydraulics"),
    Node("chassis", PHYSICS_PREDICTS, (), (*PRESSURE_CHANNELS, "f_acc", "steer"), physics="chassis"),
    Node("body", BODY[1:-1], (*BODY, "v", *WHEEL_SPEED_CHANNELS, *PRESSURE_CHANNELS, "steer"),
         (*WHEEL_SPEED_CHANNELS, "v", "ax", "yaw_rate", *PRESSURE_CHANNELS, "steer")),
)
#: ``dynamics.planar``: the chassis moves the body in the plane, so its lateral acceleration is the equations' (and
#: scored against the recordings: the tyre's cornering stiffness is fitted by what the accelerometer reads)
PLANAR_GRAPH: tuple[Node, ...] = (
    PHYSICS_GRAPH[0],
    Node("chassis", PLANAR_PREDICTS, (), PHYSICS_GRAPH[1].next_inputs, physics="chassis"),
    Node("body", BODY[2:-1], PHYSICS_GRAPH[2].history, (*PHYSICS_GRAPH[2].next_inputs, "ay")),
)
GRAPHS = {"gru": GRAPH, "physics": PHYSICS_GRAPH}


def graph_for(name: str, planar: bool = False) -> tuple[Node, ...]:
    """The graph ``dynamics.graph`` names (``GRAPHS``); a physics graph in the plane with ``planar``."""
    return PLANAR_GRAPH if name == "physics" and planar else GRAPHS[name]
WORLD_MODES = ("run", "surface")  #: how a physics graph fits its worlds (``worlds.py``)


def topological_order(graph: tuple[Node, ...] = GRAPH) -> list[Node]:
    """Modules ordered so that every t+1 input is predicted before it is used; raises on a cycle, a variable
    predicted twice, a dynamic variable nobody predicts or an input nobody provides."""
    produced_by: dict[str, str] = {}
    for node in graph:
        for var in node.predicts:
            if var in produced_by:
                raise ValueError(f"{var} is predicted by both {produced_by[var]} and {node.name}")
            produced_by[var] = node.name
    missing = [v for v in DYNAMIC_CHANNELS if v not in produced_by]
    if missing:
        raise ValueError(f"no module predicts {missing}")
    deps: dict[str, set[str]] = {}
    for node in graph:
        bad = [v for v in node.next_inputs if v not in produced_by and v not in OPERATIONAL_CHANNELS]
        if bad:
            raise ValueError(f"module {node.name}: t+1 inputs {bad} are neither predicted nor driver inputs")
        deps[node.name] = {produced_by[v] for v in node.next_inputs if v in produced_by}
    order, done = [], set()
    pending = {n.name: n for n in graph}
    while pending:
        ready = [n for name, n in pending.items() if deps[name] <= done]
        if not ready:
            raise ValueError(f"the causal graph has a cycle among {sorted(pending)}")
        for n in ready:
            order.append(n)
            done.add(n.name)
            del pending[n.name]
    return order


def draw(path: str, graph: tuple[Node, ...] = GRAPH) -> None:
    """A PNG of the graph: driver and action inputs on the left, modules in topological order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = topological_order(graph)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    pos = {"driver (f_brake, steer)": (0.0, 0.92), "valve command u": (0.0, 0.08)}
    for i, n in enumerate(order):
        pos[n.name] = (1.0 + i, (0.3, 0.75, 0.45, 0.8)[i % 4])
    owner = {v: n.name for n in graph for v in n.predicts}
    edges = set()
    for n in graph:
        for v in n.next_inputs:
            edges.add((owner.get(v, "driver (f_brake, steer)"), n.name))
        if n.action:
            edges.add(("valve command u", n.name))
    for a, b in sorted(edges):
        (x0, y0), (x1, y1) = pos[a], pos[b]
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops={"arrowstyle": "-|>", "color": "0.3", "shrinkA": 28, "shrinkB": 28})
    labels = {n.name: f"{n.name}\n{', '.join(n.predicts)}" for n in graph}
    for name, (x, y) in pos.items():
        ax.text(x, y, labels.get(name, name), ha="center", va="center", fontsize=8,
                bbox={"boxstyle": "round", "fc": "#fde3c4" if name in labels else "#dbe9f6", "ec": "0.4"})
    ax.set_xlim(-0.6, len(order) + 0.6)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.set_title("Causal graph of the dynamics model (t+1 dependencies; every module also sees its parents' "
                 "history)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
