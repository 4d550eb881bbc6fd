"""The dynamics model T(d_{t+1} | s_t, u_t): four GRU modules over their parents, Gaussian heads.

Each module runs a GRU over the normalised history of its parent channels — warmed up on the h-step window of
real observations, then carried one step at a time during a roll-out (training and the model environment roll
out the same way) — and a head FC(128, 128) with dropout that takes the GRU state, its t+1 parents (driver
inputs from the data, earlier modules' predictions) and, for the pressure module, the valve codes (one-hot). The
head outputs the mean and a bounded log-std of the normalised one-step delta of the variables it predicts.
Predicted speeds and pressures are floored at zero (they are never negative on a real car).

With ``latent > 0`` every head also reads a per-episode latent ``z`` (``latent`` numbers), drawn once when an
episode starts and kept to its end: what the window cannot tell yet — at brake onset, the surface (the driver
has not braked, so nothing in the window shows the friction; ``bench/RESULTS.md``, "The model cannot tell the
surface at brake onset"). Trained as a conditional VAE: a GRU over the whole training segment (window and the
``m`` steps to predict, with the recorded valve codes) gives the posterior ``q(z | segment)``, the loss adds its
KL divergence to a learned prior ``p(z | window)`` (a GRU over the window alone); roll-outs draw ``z`` from that
prior (``warm_up(generator=...)``) or take its mean. Where the window already shows the surface the prior is
meant to narrow onto it; at brake onset its draws spread over the surfaces (measured, and why it is off by
default: ``bench/RESULTS.md``, "A per-episode latent").
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.contract import DYNAMIC_CHANNELS, N_VALVE_CODES, OBS_CHANNELS, PHYSICAL_RANGE, WHEELS, Valve
from pipeline.dynamics.graph import PHYSICS_PREDICTS, PLANAR_PREDICTS, Node, topological_order
from pipeline.dynamics.model_config import ModelConfig
from pipeline.dynamics.physics import BrakingPhysics

LOG_STD_MIN, LOG_STD_MAX = -5.0, 1.0
IDX = {c: i for i, c in enumerate(OBS_CHANNELS)}
DYN_IDX = torch.tensor([IDX[c] for c in DYNAMIC_CHANNELS])


class ModuleNet(nn.Module):
    """GRU over a module's history parents, then the Gaussian head."""

    def __init__(self, node: Node, cfg: ModelConfig) -> None:
        super().__init__()
        self.node = node
        n_in = len(node.next_inputs) + (N_VALVE_CODES * len(WHEELS) if node.action else 0) + cfg.latent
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


class SequenceGaussian(nn.Module):
    """A diagonal Gaussian over ``z`` from a sequence ``(B, T, n_in)``: a GRU, then the mean and log-std
    ``(B, latent)`` each. The prior reads the window, the posterior the whole training segment."""

    def __init__(self, n_in: int, cfg: ModelConfig) -> None:
        super().__init__()
        self.gru = nn.GRU(n_in, cfg.hidden, batch_first=True)
        self.out = nn.Linear(cfg.hidden, 2 * cfg.latent)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, log_std = self.out(self.gru(x)[1][0]).chunk(2, dim=-1)
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class DynamicsModel(nn.Module):
    """The whole causal-graph model; all tensors in contract units outside, normalised inside."""

    def __init__(self, cfg: ModelConfig, norm: dict[str, torch.Tensor] | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.order = topological_order(cfg.graph)
        self.nets = nn.ModuleDict({n.name: ModuleNet(n, cfg) for n in self.order if not n.physics})
        chassis = [n.predicts for n in self.order if n.physics == "chassis"]
        if chassis and chassis[0] != (PLANAR_PREDICTS if cfg.planar else PHYSICS_PREDICTS):
            want = "PLANAR_PREDICTS" if cfg.planar else "PHYSICS_PREDICTS"
            raise ValueError(f"the chassis node predicts {list(chassis[0])}: with planar = {cfg.planar} its equations "
                             f"give graph.{want} (graph.graph_for)")
        if cfg.physics:
            self.physics = BrakingPhysics(len(cfg.worlds), cfg.substeps, cfg.sensor_lag, cfg.world_mode,
                                          cfg.surfaces, cfg.world_spread, cfg.pitch, cfg.valve_delay, cfg.known,
                                          cfg.coupled, cfg.planar, cfg.materials, cfg.timing)
        if cfg.latent:
            self.prior = SequenceGaussian(len(OBS_CHANNELS), cfg)
            self.posterior = SequenceGaussian(len(OBS_CHANNELS) + N_VALVE_CODES * len(WHEELS) + 1, cfg)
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
    def warm_up(self, window: torch.Tensor, generator: torch.Generator | None = None,
                lateral: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """GRU states after reading a window of real observations ``(B, h, 18)`` (contract units), and with a
        latent the episode's ``z`` (key ``"z"``): a draw from the prior ``p(z | window)`` with ``generator``, else
        the prior's mean; with a physics graph the episode's world (key ``"world"``): one recorded world drawn with
        ``generator``, else their mean (``BrakingPhysics.draw``); ``lateral (B,)``: the car's lateral speed at the
        window's first sample (m/s; a physics graph in the plane; None: 0, ``BrakingPhysics.initial_truth``)."""
        x = self.norm_obs(window)
        state = {name: net.gru(x[..., net.hist_idx])[1][0] for name, net in self.nets.items()}
        if self.cfg.physics:
            state["world"] = self.physics.draw(len(window), generator, window.device)
            if self.cfg.sensor_lag or self.cfg.pitch or self.cfg.planar:
                state["truth"] = self.physics.initial_truth(window, lateral)
            if self.cfg.valve_delay:  # the code before the window's end: no control unless the caller sets it
                state["u_prev"] = torch.full((len(window), len(WHEELS)), int(Valve.NO_CONTROL), device=window.device)
        if self.cfg.latent:
            mu, log_std = self.prior(x)
            noise = torch.randn(mu.shape, generator=generator, device=mu.device) if generator is not None else 0.0
            state["z"] = mu + noise * log_std.exp()
        return state

    def prior_of(self, window: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of ``p(z | window)`` for windows ``(B, h, 18)`` (contract units)."""
        return self.prior(self.norm_obs(window))

    def encode(self, obs: torch.Tensor, u: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The posterior of ``z`` given a segment ``obs (B, T, 18)``, ``u (B, T, 4)`` and ``valid (B, T)``
        (steps past the episode's end are zeroed)."""
        onehot = nn.functional.one_hot(u.long(), N_VALVE_CODES).flatten(2).float()
        x = torch.cat([self.norm_obs(obs), onehot, torch.ones_like(valid[..., None], dtype=obs.dtype)], -1)
        return self.posterior(x * valid[..., None].to(obs.dtype))

    def advance(self, state: dict[str, torch.Tensor], obs: torch.Tensor) -> dict[str, torch.Tensor]:
        """GRU states after one more observation ``(B, 18)`` (one GRU cell step with the GRU's own weights)."""
        x = self.norm_obs(obs)
        out = {}
        for name, net in self.nets.items():
            g = net.gru
            out[name] = torch.gru_cell(x[:, net.hist_idx], state[name], g.weight_ih_l0, g.weight_hh_l0, g.bias_ih_l0,
                                       g.bias_hh_l0)
        for k in ("z", "world"):
            if k in state:
                out[k] = state[k]
        if "truth_next" in state:  # the car's own speeds after the step ``predict`` took (``sensor_lag``)
            out["truth"] = state["truth_next"]
        if "u_now" in state:  # the codes of that step: the next step's previous ones (``valve_delay``)
            out["u_prev"] = state["u_now"]
        return out

    # --- one step -----------------------------------------------------------------------------------------
    def predict(self, state: dict[str, torch.Tensor], obs: torch.Tensor, u: torch.Tensor, driver_next: torch.Tensor,
                sample: bool = False, generator: torch.Generator | None = None
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Next observation from the state after ``obs`` (B, 18), valve codes ``u`` (B, 4) and the driver's
        inputs at t+1 ``driver_next`` (B, 18: only operational channels are read).

        Returns ``(obs_next, mean, log_std)`` — the next observation (contract units; dynamic variables from
        the model: the mean, or a sample with ``sample``) and the Gaussian over the normalised deltas (B, 15).
        A physics graph with ``sensor_lag`` puts the car's own speeds after the step in ``state["truth_next"]``;
        ``advance`` carries them.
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
            if self.cfg.latent:
                cond = torch.cat([cond, state["z"]], dim=-1)
            if node.physics:
                idx, cols = self.pred_idx[name], self.cols[name]
                pred, ls, truth = self.physics.equation(node.physics, obs, nxt, u, state.get("world"),
                                                        state.get("truth"), state.get("u_prev"))
                if "u_prev" in state:
                    state["u_now"] = u.long().clone()  # not the caller's tensor: a partial reset writes into it
                if truth is not None and "truth" in state:
                    state["truth_next"] = truth  # carried by ``advance``
                mu = (pred - obs[:, cols] - self.delta_mean[idx]) / self.delta_std[idx]
                ls = ls.clamp(LOG_STD_MIN, LOG_STD_MAX).expand_as(mu)
            else:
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


def kl_normal(mu_q: torch.Tensor, ls_q: torch.Tensor, mu_p: torch.Tensor, ls_p: torch.Tensor) -> torch.Tensor:
    """KL(q || p) of diagonal Gaussians given by means and log-stds, per row (nats), summed over dimensions."""
    return (ls_p - ls_q + 0.5 * ((2 * ls_q).exp() + (mu_q - mu_p) ** 2) / (2 * ls_p).exp() - 0.5).sum(-1)
