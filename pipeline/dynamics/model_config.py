"""The architecture of a dynamics model (``ModelConfig``), saved beside its weights: the graph, the sizes, and a
physics graph's worlds and switches. Old configs load with the defaults of keys they lack."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from pipeline.dynamics.graph import GRAPH, Node


@dataclass(frozen=True)
class ModelConfig:
    """Architecture (saved with the weights; a mismatch on load is an error)."""

    h: int = 20
    hidden: int = 128
    fc: tuple[int, ...] = (128, 128)
    dropout: float = 0.1
    graph: tuple[Node, ...] = field(default_factory=lambda: GRAPH)
    latent: int = 0  #: per-episode latent size (0: none, the paper's model)
    worlds: tuple[str, ...] = ()  #: a physics graph's fitted worlds: the training episodes' ids, one world each
    substeps: int = 5  #: a physics graph's sub-steps per 20 ms control step
    surfaces: tuple[str, ...] = ()  #: a physics graph's recorded surface label per world (the manifest's ``surface``)
    sensor_lag: bool = False  #: a physics graph's speed sensors read late; it carries the car's own speeds
    world_mode: str = "run"  #: a physics graph's worlds: ``run`` (free per run) or ``surface`` (``worlds.py``)
    world_spread: float = 0.1  #: ``surface`` worlds: a run's level within this share of its surface's
    pitch: bool = False  #: a physics graph's load transfer follows the body's pitch (a state of the roll-out)
    valve_delay: bool = False  #: a physics graph's valve codes act a fitted share of a step late
    known: tuple[float, ...] = ()  #: a physics graph's gains from the car's data sheet (``datasheet.KEYS``; (): fitted)
    coupled: bool = False  #: a physics graph's body brakes with the tyre force at the wheels' new speeds
    planar: bool = False  #: a physics graph's body moves in the plane: it slides and spins (``planar.py``)
    #: ``surface`` worlds built from road materials: ``(surface, left, right)`` each (``worlds.py``; (): none)
    materials: tuple[tuple[str, str, str], ...] = ()
    timing: tuple[float, ...] = ()  #: where a physics graph's lags and valve delay start (``physics.TIMING_KEYS``)

    @property
    def physics(self) -> bool:
        """Whether a module of the graph is the braking car's equations (``physics.py``)."""
        return any(n.physics for n in self.graph)

    def to_json(self) -> dict:
        d = asdict(self)
        d["graph"] = [asdict(n) for n in self.graph]
        return d

    @classmethod
    def from_json(cls, d: dict) -> ModelConfig:
        graph = tuple(Node(n["name"], tuple(n["predicts"]), tuple(n["history"]), tuple(n["next_inputs"]),
                           n["action"], _equations(n)) for n in d["graph"])
        return cls(d["h"], d["hidden"], tuple(d["fc"]), d["dropout"], graph, d.get("latent", 0),
                   tuple(d.get("worlds", ())), d.get("substeps", 5), tuple(d.get("surfaces", ())),
                   d.get("sensor_lag", False), d.get("world_mode", "run"), d.get("world_spread", 0.1),
                   d.get("pitch", False), d.get("valve_delay", False), tuple(d.get("known", ())),
                   d.get("coupled", False), d.get("planar", False),
                   tuple(tuple(m) for m in d.get("materials", ())), tuple(d.get("timing", ())))


def _equations(node: dict) -> str:
    """A saved node's ``physics`` (``Node.physics``): before the equations had names a physics node said ``true``,
    and its action input told the hydraulics from the chassis."""
    physics = node.get("physics", "")
    if physics is True:
        return "hydraulics" if node["action"] else "chassis"
    return physics or ""
