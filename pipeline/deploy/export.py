"""The policy's exports (TorchScript and ONNX opset 17) and the runtimes that run them on numpy arrays.

Both map ``window (B, h, 18)`` float32 observations in contract units (oldest first; the normalisation is inside
the graph) — and, for a policy whose actor or yaw guard takes it, ``heading (B,)``, the heading error since brake
onset in rad — to ``logits (B, 4, 4)`` and ``codes (B, 4)`` int64 (wheel order fl, fr, rl, rr; contract valve
codes; for a policy whose decisions are slip targets, ``policy/decisions.py``, the graph holds the inner loop too
and ``logits`` is the one-hot of the codes). A file that its runtime cannot load is a ``ValueError`` naming it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pipeline.contract import OBS_CHANNELS
from pipeline.policy.act import Policy

TORCHSCRIPT, ONNX = "policy.ts", "policy.onnx"
OPSET = 17
DAMAGED = "the bundle is damaged: pull it again (`reinvbc pull`)"


class PolicyGraph(nn.Module):
    """The exported computation: the policy's input features (``policy/features.py``), actor, argmax per wheel."""

    def __init__(self, policy: Policy) -> None:
        super().__init__()
        self.policy = policy.frozen()
        self.actor = self.policy.actor
        self.register_buffer("mean", self.policy.obs_mean)
        self.register_buffer("std", self.policy.obs_std)

    def forward(self, window: torch.Tensor, heading: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.policy.code_scores(window, heading)
        return logits, logits.argmax(-1)


def _example(policy: Policy) -> tuple[torch.Tensor, ...]:
    """Example inputs: the window, and for a policy that takes it (its actor or its yaw guard) the heading error
    since onset (B,) rad."""
    window = torch.zeros(2, policy.h, len(OBS_CHANNELS))
    return (window, torch.zeros(2)) if policy.takes_heading else (window,)


def export_torchscript(policy: Policy, path: Path) -> None:
    graph = PolicyGraph(policy).eval()
    with torch.no_grad():
        torch.jit.save(torch.jit.trace(graph, _example(policy)), str(path))


def export_onnx(policy: Policy, path: Path) -> None:
    graph = PolicyGraph(policy).eval()
    names = ["window", "heading"][:len(_example(policy))]
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(graph, _example(policy), str(path), dynamo=False,
                          input_names=names, output_names=["logits", "codes"], opset_version=OPSET,
                          dynamic_axes={**{n: {0: "batch"} for n in names}, "logits": {0: "batch"},
                                        "codes": {0: "batch"}})


class Runtime:
    """A loaded export: ``logits(window[, heading])`` and ``act(...)`` on numpy arrays ``(B, h, 18)`` float32 (and
    the heading error ``(B,)`` rad for a policy whose actor or yaw guard takes it: ``takes_heading``)."""

    kind: str
    takes_heading: bool = False

    def logits(self, window: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        raise NotImplementedError

    def _inputs(self, window: np.ndarray, heading: np.ndarray | None) -> list[np.ndarray]:
        window = np.ascontiguousarray(window, dtype=np.float32)
        if not self.takes_heading:
            return [window]
        return [window, np.zeros(len(window), np.float32) if heading is None
                else np.ascontiguousarray(heading, dtype=np.float32)]

    def act(self, window: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        return self.logits(window, heading).argmax(-1).astype(np.int64)


class TorchScriptRuntime(Runtime):
    kind = "torchscript"

    def __init__(self, path: Path, threads: int = 1) -> None:
        torch.set_num_threads(threads)
        try:
            self.module = torch.jit.load(str(path)).eval()
        except (RuntimeError, ValueError, EOFError) as exc:  # a cut or altered archive, a foreign file
            raise ValueError(f"{path}: not a TorchScript module torch can load ({type(exc).__name__}); "
                             f"{DAMAGED}") from None
        self.takes_heading = len(list(self.module.graph.inputs())) == 3  # self, window, heading

    @torch.no_grad()
    def logits(self, window: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        return self.module(*(torch.from_numpy(x) for x in self._inputs(window, heading)))[0].numpy()


class OnnxRuntime(Runtime):
    kind = "onnx"

    def __init__(self, path: Path, threads: int = 1) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime's errors (InvalidProtobuf, InvalidGraph, Fail...) subclass Exception
            raise ValueError(f"{path}: not an ONNX model onnxruntime can load ({type(exc).__name__}); "
                             f"{DAMAGED}") from None
        self.takes_heading = [i.name for i in self.session.get_inputs()] == ["window", "heading"]

    def logits(self, window: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        feed = dict(zip(("window", "heading"), self._inputs(window, heading), strict=False))
        return self.session.run(["logits"], feed)[0]


RUNTIMES = {"onnx": (OnnxRuntime, ONNX), "torchscript": (TorchScriptRuntime, TORCHSCRIPT)}
