"""The worlds of a physics graph: the friction each recorded run shows, and how a model episode draws one.

A *world* is a row ``(mu_left, mu_right, a_left, a_right, b_left, b_right)``: per side of the car (split friction)
the peak level ``mu`` and the shape ``a, b`` of Burckhardt's curve ``mu (1 - exp(-a s) - b s)``. Two ways to fit
them (``dynamics.worlds``):

- ``run``: a free ``(mu_left, mu_right)`` per recorded run and one shape for every world. A run's level and the
  shape trade against each other: a run whose wheels lock shows only ``mu(1)``, one held near the peak only the
  rise, so the fit explains a curve of the wrong shape by worlds of the wrong level, per controller
  (``bench/RESULTS.md``, "What the tyre fit gets wrong": asphalt runs of ``random`` at 0.90, of ``rule`` at 1.35);
- ``surface``: one world per recorded surface label (the run sheet's ``surface``: the same road), with its own
  shape per side, and each run's level within a factor ``exp(+-spread)`` (0.1: about +-10 %, the track's
  day-to-day change) of its surface's. Runs of every controller on one road must then be one curve, so the curve's
  rise (held runs) and its fall-off (locked runs) are both identified. A run without a label has a level of its
  own; the unlabelled runs share one shape. With ``materials`` (``dynamics.materials``, e.g. ``{split: [high,
  low]}``) a surface is built from road materials, one per side: a surface not named there is one material under
  both sides, a split surface the named surfaces' materials side by side, so that the split runs' low side has the
  level and the curve of the low runs (fitted from all of them) and not a curve of its own (without it: a = 2.4-3.7
  on the split runs' low side, 10-13 on the low runs, the road's 38; ``bench/RESULTS.md``).

Either way a model episode draws one recorded run's world and keeps it to its end: one of the roads the car has
shown, not a blend of them; the policy does not see it.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.dynamics.graph import WORLD_MODES as MODES

WORLD_INIT = (0.8, 0.8)  #: mu_left, mu_right before fitting
SHAPE_INIT = (25.0, 0.4)  #: the tyre curve's a, b before fitting
WIDTH = 6  #: numbers per world row: mu, a, b per side (left, right)
LOG_RANGE = 4.0  #: every fitted gain stays within a factor exp(4) ~ 55 of its starting value


def gain(log_multiple: torch.Tensor) -> torch.Tensor:
    """A fitted positive multiple of a starting value, within ``exp(+-LOG_RANGE)`` of it (a diverging fit cannot
    overflow the equations)."""
    return log_multiple.clamp(-LOG_RANGE, LOG_RANGE).exp()


def groups_of(surfaces: tuple[str, ...], n: int) -> tuple[list[int], list[int]]:
    """Per world its level group and its shape group: worlds of one non-empty surface label share both; unlabelled
    ones (and worlds past the labels) get a level group each and share one shape group."""
    levels: dict[str, int] = {}
    shapes: dict[str, int] = {}
    level, shape = [], []
    for i in range(n):
        label = surfaces[i] if i < len(surfaces) else ""
        level.append(levels.setdefault(label if label else f"\0{i}", len(levels)))
        shape.append(shapes.setdefault(label, len(shapes)))
    return level, shape


def sides_of(surfaces: tuple[str, ...], n: int, materials: tuple[tuple[str, str, str], ...]
             ) -> tuple[list[list[int]], list[list[int]], int, int]:
    """Per world and side (left, right) its material's level slot and shape slot, and the numbers of slots, for
    ``materials`` ``((surface, left, right), ...)``: a named surface runs on those two materials, any other label
    on its own under both sides; an unlabelled world has levels of its own (one per side), the unlabelled worlds
    one shape."""
    named = {m[0]: (m[1], m[2]) for m in materials}
    levels: dict[str, int] = {}
    shapes: dict[str, int] = {}
    level, shape = [], []
    for i in range(n):
        label = surfaces[i] if i < len(surfaces) else ""
        pair = named.get(label, (label, label)) if label else (f"\0{i}.left", f"\0{i}.right")
        level.append([levels.setdefault(x, len(levels)) for x in pair])
        shape.append([shapes.setdefault(x if label else "", len(shapes)) for x in pair])
    return level, shape, len(levels), len(shapes)


class WorldTable(nn.Module):
    """The fitted worlds of ``n`` recorded runs (``mode`` and ``spread`` as in the module docstring)."""

    def __init__(self, n: int, mode: str = "run", surfaces: tuple[str, ...] = (), spread: float = 0.1,
                 materials: tuple[tuple[str, str, str], ...] = ()) -> None:
        super().__init__()
        if mode not in MODES:
            raise ValueError(f"unknown worlds mode {mode!r}; known: {', '.join(MODES)}")
        if materials and mode != "surface":
            raise ValueError("road materials (dynamics.materials) build surface worlds: they need worlds: surface")
        self.mode, self.spread, self.labels = mode, spread, tuple(surfaces)
        n = max(n, 1)
        # run: log multiples of WORLD_INIT per run; surface: each run's deviation, spread * tanh(.) in log
        self.world = nn.Parameter(torch.zeros(n, len(WORLD_INIT)))
        self.register_buffer("w0", torch.tensor(WORLD_INIT), persistent=False)
        self.register_buffer("shape0", torch.tensor(SHAPE_INIT), persistent=False)
        self.pool: torch.Tensor | None = None  #: worlds a draw may pick (None: all); see ``use_worlds``
        if mode == "run":
            self.shape = nn.Parameter(torch.zeros(2))  # log multiples of SHAPE_INIT, one shape for all
            return
        if materials:  # a slot per material: level (log multiple), shape (a | b log multiples)
            level, shape, n_level, n_shape = sides_of(self.labels, n, materials)
            self.group_world = nn.Parameter(torch.zeros(n_level, 1))
            self.group_shape = nn.Parameter(torch.zeros(n_shape, 1, 2))
        else:  # a slot per surface label and side
            group, shape_group = groups_of(self.labels, n)
            level = [[2 * g, 2 * g + 1] for g in group]
            shape = [[2 * g, 2 * g + 1] for g in shape_group]
            self.group_world = nn.Parameter(torch.zeros(max(group) + 1, 2))  # log multiples: mu_left, mu_right
            self.group_shape = nn.Parameter(torch.zeros(max(shape_group) + 1, 2, 2))  # (side, a | b) log multiples
        self.register_buffer("level_slot", torch.tensor(level), persistent=False)  # (n, side)
        self.register_buffer("shape_slot", torch.tensor(shape), persistent=False)  # (n, side)

    def _rows(self, rows: torch.Tensor, deviation: torch.Tensor) -> torch.Tensor:
        """World rows ``(n, 6)`` of the groups of recorded runs ``rows (n,)`` with log deviations ``(n, 2)`` of
        the level."""
        mu = self.w0 * gain(self.group_world.reshape(-1)[self.level_slot[rows]] + deviation)
        shape = self.shape0 * gain(self.group_shape.reshape(-1, 2)[self.shape_slot[rows]])  # (n, side, a | b)
        return torch.cat([mu, shape[..., 0], shape[..., 1]], 1)

    def deviation(self, raw: torch.Tensor) -> torch.Tensor:
        """A run's log deviation from its surface's level: within ``+-spread``."""
        return self.spread * torch.tanh(raw)

    def worlds(self, rows: torch.Tensor | None = None) -> torch.Tensor:
        """World rows ``(n, 6)`` of the recorded runs ``rows`` (all when None)."""
        rows = torch.arange(len(self.world), device=self.world.device) if rows is None else rows
        if self.mode == "surface":
            return self._rows(rows, self.deviation(self.world[rows]))
        mu = self.w0 * gain(self.world[rows])
        a, b = self.shape0 * gain(self.shape)
        return torch.cat([mu, (a * mu.new_ones(len(mu), 2)), (b * mu.new_ones(len(mu), 2))], 1)

    def start_for(self, labels: list[str]) -> torch.Tensor:
        """Where the fit of a run the model was not trained on starts ``(E, 6)``: its surface's world when the label
        is one of the model's (``surface``), else the mean of every recorded world."""
        mean = self.worlds().detach().mean(0)
        out = mean.repeat(len(labels), 1)
        for i in self.known(labels).nonzero()[:, 0].tolist():
            row = torch.tensor([self.labels.index(labels[i])], device=out.device)
            out[i] = self._rows(row, self.world.new_zeros(1, 2)).detach()[0]
        return out

    def known(self, labels: list[str]) -> torch.Tensor:
        """``(E,)`` bool: which of ``labels`` name a surface this table has a world of (``surface`` only)."""
        return torch.tensor([self.mode == "surface" and bool(x) and x in self.labels for x in labels],
                            dtype=torch.bool, device=self.world.device)

    def relevel(self, start: torch.Tensor, raw: torch.Tensor, known: torch.Tensor) -> torch.Tensor:
        """``start (E, 6)`` with its levels scaled by ``raw (E, 2)`` (log): within ``exp(+-spread)`` for runs of a
        known surface (``known (E,)``, :meth:`known`), within the gains' range otherwise."""
        bounded = torch.where(known[:, None], self.deviation(raw), raw.clamp(-LOG_RANGE, LOG_RANGE))
        return torch.cat([start[:, :2] * bounded.exp(), start[:, 2:]], 1)

    def use_worlds(self, rows: torch.Tensor | None) -> None:
        """Restrict the draws to the worlds ``rows`` (e.g. one surface's recorded runs); None: every world."""
        self.pool = None if rows is None else torch.as_tensor(rows, dtype=torch.long)

    def draw(self, n: int, generator: torch.Generator | None, device: torch.device) -> torch.Tensor:
        """Worlds for ``n`` new model episodes ``(n, 6)``: each one recorded world drawn uniformly from the pool
        with ``generator``; without one the pool's mean world (the validation's open-loop replay)."""
        pool = torch.arange(len(self.world), device=device) if self.pool is None else self.pool.to(device)
        if generator is None:
            return self.worlds(pool).mean(0, keepdim=True).repeat(n, 1)
        pick = torch.randint(len(pool), (n,), generator=generator, device=generator.device).to(device)
        return self.worlds(pool[pick])
