"""The dynamics model T(d_{t+1} | s_t, u_t): four GRU modules over their parents, Gaussian heads.

Each module runs a GRU over the normalised history of its parent channels — warmed up on the h-step window of
real observations, then carried one step at a time during a roll-out (training and the model environment roll
out the same way) — and a head FC(128, 128) with dropout that takes the GRU state, its t+1 parents (driver
inputs from the data, earlier modules' predictions) and, for the pressure module, the valve codes (one-hot). The
head outputs the mean and a bounded log-std of the normalised one-step delta of the variables it predicts.
Predicted speeds and pressures are floored at zero (they are never negative on a real car).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import torch
from torch import nn

from pipeline.contract import DYNAMIC_CHANNELS, N_VALVE_CODES, OBS_CHANNELS, PHYSICAL_RANGE, WHEELS
from pipeline.dynamics.graph import GRAPH, Node, topological_order

LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0
IDX = {c: i for i, c in enumerate(OBS_CHANNELS)}
DYN_IDX = torch.tensor([IDX[c] for c in DYNAMIC_CHANNELS])


@dataclass(frozen=True)
class ModelConfig:
    """Architecture (saved with the weights; a mismatch on load is an error)."""

    h: int = 20
    hidden: int = 128
    fc: tuple[int, ...] = (128, 128)
    dropout: float = 0.1
    graph: tuple[Node, ...] = field(default_factory=lambda: GRAPH)

    def to_json(self) -> dict:
        d = asdict(self)
        d["graph"] = [asdict(n) for n in self.graph]
        return d

    @classmethod
    def from_json(cls, d: dict) -> ModelConfig:
        graph = tuple(Node(n["name"], tuple(n["predicts"]), tuple(n["history"]), tuple(n["next_inputs"]),
                           n["action"]) for n in d["graph"])
        return cls(d["h"], d["hidden"], tuple(d["fc"]), d["dropout"], graph)


class ModuleNet(nn.Module):
    """GRU over a module's history parents, then the Gaussian head."""

    def __init__(self, node: Node, cfg: ModelConfig) -> None:
        super().__init__()
        self.node = node
        n_in = len(node.next_inputs) + (N_VALVE_CODES * len(WHEELS) if node.action else 0)
        self.gru = nn.GRU(len(node.history), cfg.hidden, batch_first=True)
        layers: list[nn.Module] = []
        width = cfg.hidden + n_in
        for w in cfg.fc:
            layers += [nn.Linear(width, w), nn.SiLU(), nn.Dropout(cfg.dropout)]
            width = w
        self.body = nn.Sequential(*layers)
        self.mean = nn.Linear(width, len(node.predicts))
        self.log_std = nn.Linear(width, len(node.predicts))
        self.hist_idx = torch.tensor([IDX[c] for c in node.history])

    def head(self, hidden: torch.Tensor, nxt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.body(torch.cat([hidden, nxt], dim=-1))
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(self.log_std(z)) + 1)
        return self.mean(z), log_std


class DynamicsModel(nn.Module):
    """The whole causal-graph model; all tensors in contract units outside, normalised inside."""

    def __init__(self, cfg: ModelConfig, norm: dict[str, torch.Tensor] | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.order = topological_order(cfg.graph)
        self.nets = nn.ModuleDict({n.name: ModuleNet(n, cfg) for n in self.order})
        zeros, ones = torch.zeros(len(OBS_CHANNELS)), torch.ones(len(OBS_CHANNELS))
        nd = len(DYNAMIC_CHANNELS)
        norm = norm or {"obs_mean": zeros, "obs_std": ones, "delta_mean": torch.zeros(nd), "delta_std": torch.ones(nd)}
        for k, v in norm.items():
            self.register_buffer(k, v.clone().float())
        self.pred_idx = {n.name: torch.tensor([DYNAMIC_CHANNELS.index(c) for c in n.predicts]) for n in self.order}
        self.next_idx = {n.name: torch.tensor([IDX[c] for c in n.next_inputs]) for n in self.order}
        self.cols = {n.name: DYN_IDX[self.pred_idx[n.name]] for n in self.order}
        self.driver_idx = torch.tensor([IDX[c] for c in ("f_brake", "f_acc", "steer")])
        low = torch.full((len(OBS_CHANNELS),), -torch.inf)
        for c in (*DYNAMIC_CHANNELS,):
            if PHYSICAL_RANGE[c][0] == 0.0:  # speeds and pressures are never negative
                low[IDX[c]] = 0.0
        self.register_buffer("floor", low, persistent=False)

    # --- normalisation ------------------------------------------------------------------------------------
    def norm_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_mean) / self.obs_std

    # --- recurrent state ----------------------------------------------------------------------------------
    def warm_up(self, window: torch.Tensor) -> dict[str, torch.Tensor]:
        """GRU states after reading a window of real observations ``(B, h, 18)`` (contract units)."""
        x = self.norm_obs(window)
        return {n.name: self.nets[n.name].gru(x[..., self.nets[n.name].hist_idx])[1][0] for n in self.order}

    def advance(self, state: dict[str, torch.Tensor], obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """GRU states after one more observation ``(B, 18)`` (one GRU cell step with the GRU's own weights)."""
        x = self.norm_obs(obs)
        out = {}
        for name, net in self.nets.items():
            g = net.gru
            out[name] = torch.gru_cell(x[:, net.hist_idx], state[name], g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0,
                                       g.bias_hh_l0)
        return out

    # --- one step -----------------------------------------------------------------------------------------
    def predict(self, state: dict[str, torch.Tensor], obs: torch.Tensor, u: torch.Tensor, driver_next: torch.Tensor,
                sample: bool = False, generator: torch.Generator | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Next observation from the state after ``obs`` (B, 18), valve codes ``u`` (B, 4) and the driver's
        inputs at t+1 ``driver_next`` (B, 18: only operational channels are read).

        Returns ``(obs_next, mean, log_std)`` — the next observation (contract units; dynamic variables from
        the model: the mean, or a sample with ``sample``) and the Gaussian over the normalised deltas (B, 15).
        """
        nxt = obs.clone()
        nxt[:, self.driver_idx] = driver_next[:, self.driver_idx]
        means, log_stds = [], []
        for node in self.order:
            name = node.name
            ni = self.next_idx[name]
            cond = (nxt[:, ni] - self.obs_mean[ni]) / self.obs_std[ni]
            if node.action:
                cond = torch.cat([cond, nn.functional.one_hot(u.long(), N_VALVE_CODES).flatten(1).float()], dim=-1)
            mu, ls = self.nets[name].head(state[name], cond)
            means.append(mu)
            log_stds.append(ls)
            idx = self.pred_idx[name]
            z = mu + torch.randn(mu.shape, generator=generator, device=mu.device) * ls.exp() if sample else mu
            cols = self.cols[name]
            nxt[:, cols] = torch.maximum(obs[:, cols] + z * self.delta_std[idx] + self.delta_mean[idx],
                                         self.floor[cols])
        order = torch.cat([self.pred_idx[n.name] for n in self.order])
        mean = torch.empty(obs.shape[0], len(DYNAMIC_CHANNELS), device=obs.device)
        log_std = torch.empty_like(mean)
        mean[:, order], log_std[:, order] = torch.cat(means, -1), torch.cat(log_stds, -1)
        return nxt, mean, log_std

    def target(self, obs: torch.Tensor, obs_next: torch.Tensor) -> torch.Tensor:
        """The normalised delta the model should predict (B, 15)."""
        return ((obs_next - obs)[:, DYN_IDX] - self.delta_mean) / self.delta_std


def gaussian_nll(mean: torch.Tensor, log_std: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-element negative log-likelihood of a diagonal Gaussian (constant dropped)."""
    return 0.5 * ((target - mean) / log_std.exp()) ** 2 + log_std
