"""The deployment bundle: the policy exported to TorchScript and ONNX, verified against the torch policy.

A bundle folder holds ``policy.ts`` (TorchScript) and ``policy.onnx`` (ONNX opset 17), both mapping
``window (B, h, 18)`` float32 observations in contract units (oldest first; the normalisation is inside the
graph) — and, for a policy whose actor or yaw guard takes it, ``heading (B,)``, the heading error since brake onset
in rad — to ``logits (B, 4, 4)`` and ``codes (B, 4)`` int64 (wheel order fl, fr, rl, rr; contract valve codes;
for a policy whose decisions are slip targets, ``policy/decisions.py``, the graph holds the inner loop too and
``logits`` is the one-hot of the codes);
``normalisation.json`` (mean and std per channel and the input's layout with its slip features, for anyone
reimplementing it on a microcontroller);
the DBC and the signal map the controller decodes with; and ``bundle.json`` — h, channels, action codes,
SHA-256 of every file, provenance (registry version, MLflow run ids, dataset digest, git commit) and the
verification: on ``n`` recorded states the exports' logits differ from the torch policy's by at most
``LOGIT_TOLERANCE`` and their codes equal the torch policy's on every state (states where a wheel's two best
logits are within the tolerance of each other count as ties, where either code is right); otherwise no bundle
is written. ``load_bundle`` refuses a bundle whose files differ from their hashes, and a ``slip_yaw`` bundle whose
exports take no heading error (exported before the yaw guard used it: they would brake with the old guard).
"""

from __future__ import annotations

import json
import shutil
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pipeline.canbus.dbc import file_sha256
from pipeline.contract import OBS_CHANNELS, WHEELS, Valve
from pipeline.fileio import atomic_dir, write_json
from pipeline.policy.act import Policy
from pipeline.policy.decisions import describe, uses_heading
from pipeline.policy.features import input_layout

FORMAT = "reinvbc-bundle/1"
MANIFEST = "bundle.json"
TORCHSCRIPT, ONNX = "policy.ts", "policy.onnx"
LOGIT_TOLERANCE = 1e-3  #: largest |logit difference| accepted (float32 rounding of another runtime; codes must agree)
OPSET = 17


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
        self.module = torch.jit.load(str(path)).eval()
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
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.takes_heading = [i.name for i in self.session.get_inputs()] == ["window", "heading"]

    def logits(self, window: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        feed = dict(zip(("window", "heading"), self._inputs(window, heading), strict=False))
        return self.session.run(["logits"], feed)[0]


RUNTIMES = {"onnx": (OnnxRuntime, ONNX), "torchscript": (TorchScriptRuntime, TORCHSCRIPT)}


@dataclass(frozen=True)
class Verification:
    """How an export compares with the torch policy on the same states."""

    runtime: str
    n_states: int
    code_agreement: float  #: share of the decided states (below) with all four codes equal
    max_logit_diff: float
    n_ties: int = 0  #: states where a wheel's two best torch logits lie within the tolerance (either code is right)

    @property
    def ok(self) -> bool:
        return self.code_agreement == 1.0 and self.max_logit_diff <= LOGIT_TOLERANCE


def verify(policy: Policy, runtime: Runtime, states: np.ndarray) -> Verification:
    """Codes and logits of ``runtime`` vs the torch policy on ``states (N, h, 18)`` (for a policy that takes the
    heading error, with heading errors spread over +-3 deg, the same for both)."""
    heading = np.linspace(-0.05, 0.05, len(states), dtype=np.float32) if policy.takes_heading else None
    with torch.no_grad():
        ref = policy.code_scores(torch.as_tensor(states, dtype=torch.float32),
                                 None if heading is None else torch.from_numpy(heading)).numpy()
    got = runtime.logits(states, heading)
    top2 = np.sort(ref, axis=-1)[..., -2:]
    tie = np.any(top2[..., 1] - top2[..., 0] <= LOGIT_TOLERANCE, axis=1)
    same = np.all(got.argmax(-1) == ref.argmax(-1), axis=1)
    agree = float(np.mean(same[~tie])) if np.any(~tie) else 1.0
    return Verification(runtime.kind, len(states), agree, float(np.max(np.abs(got - ref))), int(tie.sum()))


def write_bundle(policy: Policy, out: str | Path, states: np.ndarray, dbc: Path, signals: Path,
                 provenance: dict) -> dict:
    """Export, verify on ``states`` and write the bundle atomically; raises ``ValueError`` (and writes nothing)
    when an export disagrees with the torch policy."""
    if states.ndim != 3 or states.shape[1:] != (policy.h, len(OBS_CHANNELS)):
        raise ValueError(f"verification states must be (N, {policy.h}, {len(OBS_CHANNELS)}), got {states.shape}")
    with atomic_dir(out) as tmp:
        export_torchscript(policy, tmp / TORCHSCRIPT)
        export_onnx(policy, tmp / ONNX)
        checks = [verify(policy, cls(tmp / name), states) for cls, name in RUNTIMES.values()]
        bad = [c for c in checks if not c.ok]
        if bad:
            raise ValueError("refusing to write the bundle: " + "; ".join(
                f"{c.runtime} agrees on {c.code_agreement:.4%} of {c.n_states} states, max logit difference "
                f"{c.max_logit_diff:.2e} (tolerance {LOGIT_TOLERANCE:g})" for c in bad))
        write_json(tmp / "normalisation.json", {"channels": list(OBS_CHANNELS), "h": policy.h,
                                                "mean": policy.obs_mean.tolist(), "std": policy.obs_std.tolist(),
                                                "input": input_layout(), "decisions": describe(policy.decisions)})
        shutil.copy2(dbc, tmp / dbc.name)
        shutil.copy2(signals, tmp / signals.name)
        files = sorted(p.name for p in tmp.iterdir())
        manifest = {
            "format": FORMAT, "h": policy.h, "channels": list(OBS_CHANNELS), "wheels": list(WHEELS),
            "valve_codes": {v.name.lower(): int(v) for v in Valve}, "dt_control_s": 0.02,
            "inputs": {"window": ["batch", policy.h, len(OBS_CHANNELS)],
                       **({"heading": ["batch"], "heading_params": {"steering_ratio": policy.steering_ratio,
                                                                    "wheelbase_m": policy.wheelbase_m}}
                          if policy.takes_heading else {})},
            "outputs": {"logits": ["batch", 4, 4], "codes": ["batch", 4]},
            "decisions": describe(policy.decisions),  # slip: the graph holds the inner loop; logits are one-hot codes
            "dbc": dbc.name, "signal_map": signals.name,
            "parameters": int(sum(p.numel() for p in policy.actor.parameters())),
            "sha256": {f: file_sha256(tmp / f) for f in files},
            "verification": [{**c.__dict__, "ok": c.ok} for c in checks], "logit_tolerance": LOGIT_TOLERANCE,
            "provenance": provenance,
        }
        write_json(tmp / MANIFEST, manifest)
    return manifest


def load_bundle(folder: str | Path, runtime: str = "onnx", threads: int = 1) -> tuple[dict, Runtime]:
    """The manifest and a runtime of a bundle; files whose SHA-256 differ from the manifest are refused, and so is
    a ``slip_yaw`` bundle whose export takes no heading error (exported before its yaw guard used it)."""
    folder = Path(folder)
    path = folder / MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"no bundle at {folder} (missing {MANIFEST}); make one with `reinvbc pull`")
    manifest = json.loads(path.read_text())
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{path}: format {manifest.get('format')!r}, expected {FORMAT!r}")
    if manifest["channels"] != list(OBS_CHANNELS):
        raise ValueError(f"{folder}: the bundle's channels differ from this code's data contract")
    for name, sha in manifest["sha256"].items():
        if file_sha256(folder / name) != sha:
            raise ValueError(f"{folder / name}: SHA-256 differs from {MANIFEST}; the bundle was modified")
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {sorted(RUNTIMES)}")
    cls, name = RUNTIMES[runtime]
    rt = cls(folder / name, threads)
    kind = manifest.get("decisions", {}).get("kind", "valve")
    if uses_heading(kind) and not rt.takes_heading:
        raise ValueError(f"{folder / name}: a {kind} export without the heading input, made before the yaw guard "
                         f"took the heading error since brake onset; it would brake with the old guard: re-export "
                         f"it (`reinvbc pull`)")
    return manifest, rt
