"""The deployment bundle: the policy exported to TorchScript and ONNX (``deploy/export.py``), verified against the
torch policy, with the registered weights it was exported from.

A bundle folder holds ``policy.ts`` and ``policy.onnx`` (their inputs and outputs: ``deploy/export.py``);
``normalisation.json`` (mean and std per channel and the input's layout with its slip features, for anyone
reimplementing it on a microcontroller); the DBC and the signal map the controller decodes with; for a bundle made
from a registered version (``reinvbc pull``), ``registered/policy.pt`` and ``registered/config.json``, the
registered weights byte for byte; and ``bundle.json`` (``deploy/manifest.py``) — h, channels, action codes, the
SHA-256 of every other file, ``registered`` (the registered model, its version and the SHA-256 of its weights and
config, which the registry must confirm: ``deploy/anchor.py``), provenance (MLflow run ids, dataset digest, git
commit) and the verification: on ``n`` recorded states the exports' logits differ from the torch policy's by at
most ``LOGIT_TOLERANCE`` and their codes equal the torch policy's on every state (states where a wheel's two best
logits are within the tolerance of each other count as ties, where either code is right); otherwise no bundle is
written.

``load_bundle`` refuses, with a one-line ``ValueError`` naming the file: a cut or invalid ``bundle.json`` or one
without a key it needs; a file of the bundle not hashed in it, a hashed file missing, a file whose SHA-256 differs;
an export its runtime cannot load; a ``slip_yaw`` bundle whose exports take no heading error (exported before the
yaw guard used it: they would brake with the old guard); and, at every start (``check_export``), an export that
does not compute what the bundle's registered weights compute on ``STARTUP_STATES`` fresh random states, or a
manifest whose h, decisions or heading parameters differ from the weights' config — an export altered and
re-hashed in ``bundle.json`` is caught there, because the weights it is compared with are anchored in the registry.
"""

from __future__ import annotations

import math
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.contract import OBS_CHANNELS, WHEELS, Valve
from pipeline.deploy.export import (
    ONNX,
    OPSET,
    RUNTIMES,
    TORCHSCRIPT,
    OnnxRuntime,
    Runtime,
    TorchScriptRuntime,
    export_onnx,
    export_torchscript,
)
from pipeline.deploy.manifest import FORMAT, MANIFEST, REPULL, WEIGHTS_DIR, check_files, file_hashes, read_manifest
from pipeline.fileio import atomic_dir, write_json
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy
from pipeline.policy.decisions import describe, uses_heading
from pipeline.policy.features import input_layout

__all__ = ["FORMAT", "LOGIT_TOLERANCE", "MANIFEST", "ONNX", "OPSET", "RUNTIMES", "STARTUP_STATES", "TORCHSCRIPT",
           "WEIGHTS_DIR", "OnnxRuntime", "Registered", "Runtime", "TorchScriptRuntime", "Verification",
           "check_export", "load_bundle", "verify", "write_bundle"]

LOGIT_TOLERANCE = 1e-3  #: largest |logit difference| accepted (float32 rounding of another runtime; codes must agree)
STARTUP_STATES = 256  #: random windows an export is compared with the weights on when a bundle is loaded


@dataclass(frozen=True)
class Registered:
    """The registered version a bundle is made from: model name, version, and its downloaded checkpoint folder
    (``policy.pt`` + ``config.json``, already checked against the registry by the caller)."""

    model: str
    version: int
    folder: Path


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
                 provenance: dict, registered: Registered | None = None) -> dict:
    """Export, verify on ``states`` and write the bundle atomically (with the registered weights of
    ``registered``, from which ``policy`` was loaded); raises ``ValueError`` (and writes nothing) when an export
    disagrees with the torch policy."""
    if states.ndim != 3 or states.shape[1:] != (policy.h, len(OBS_CHANNELS)):
        raise ValueError(f"verification states must be (N, {policy.h}, {len(OBS_CHANNELS)}), got {states.shape}")
    with atomic_dir(out, marker=MANIFEST) as tmp:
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
        record = {}
        if registered is not None:
            (tmp / WEIGHTS_DIR).mkdir()
            for name in checkpoint.DIGESTS.values():
                shutil.copy2(registered.folder / name, tmp / WEIGHTS_DIR / name)
            record = {"registered": {"model": registered.model, "version": int(registered.version),
                                     **checkpoint.digests(tmp / WEIGHTS_DIR)}}
        manifest = {
            "format": FORMAT, "h": policy.h, "channels": list(OBS_CHANNELS), "wheels": list(WHEELS),
            "valve_codes": {v.name.lower(): int(v) for v in Valve}, "dt_control_s": 0.02,
            "inputs": {"window": ["batch", policy.h, len(OBS_CHANNELS)],
                       **({"heading": ["batch"], "heading_params": _heading_params(policy)}
                          if policy.takes_heading else {})},
            "outputs": {"logits": ["batch", 4, 4], "codes": ["batch", 4]},
            "decisions": describe(policy.decisions),  # slip: the graph holds the inner loop; logits are one-hot codes
            "dbc": dbc.name, "signal_map": signals.name,
            "parameters": int(sum(p.numel() for p in policy.actor.parameters())),
            "sha256": file_hashes(tmp), **record,
            "verification": [{**c.__dict__, "ok": c.ok} for c in checks], "logit_tolerance": LOGIT_TOLERANCE,
            "provenance": provenance,
        }
        write_json(tmp / MANIFEST, manifest)
    return manifest


def load_bundle(folder: str | Path, runtime: str = "onnx", threads: int = 1) -> tuple[dict, Runtime]:
    """The manifest and a runtime of an intact bundle (the refusals: module docstring). Whether its weights are
    the registered ones is :func:`pipeline.deploy.anchor.trace`'s question."""
    folder = Path(folder)
    if runtime not in RUNTIMES:
        raise ValueError(f"runtime must be one of {sorted(RUNTIMES)}")
    manifest = read_manifest(folder)
    if manifest["channels"] != list(OBS_CHANNELS):
        raise ValueError(f"{folder}: the bundle's channels differ from this code's data contract")
    for key, within in (("decisions", manifest), ("heading_params", manifest["inputs"])):
        if not isinstance(within.get(key, {}), dict):
            raise ValueError(f"{folder / MANIFEST}: {key!r} is {within[key]!r}, not a JSON object; {REPULL}")
    cls, name = RUNTIMES[runtime]
    check_files(folder, manifest, (name, manifest["dbc"], manifest["signal_map"]))
    rt = cls(folder / name, threads)
    kind = manifest.get("decisions", {}).get("kind", "valve")
    if uses_heading(kind) and not rt.takes_heading:
        raise ValueError(f"{folder / name}: a {kind} export without the heading input, made before the yaw guard "
                         f"took the heading error since brake onset; it would brake with the old guard: re-export "
                         f"it (`reinvbc pull`)")
    if any(f.startswith(f"{WEIGHTS_DIR}/") for f in manifest["sha256"]):
        check_export(folder, manifest, rt)
    elif "registered" in manifest:  # a pulled bundle whose weights were taken out: its export cannot be checked
        raise ValueError(f"{folder / WEIGHTS_DIR}: the registered weights of this pulled bundle are missing, so its "
                         f"export cannot be checked; {REPULL}")
    return manifest, rt


def check_export(folder: Path, manifest: dict, rt: Runtime, n: int = STARTUP_STATES) -> Verification:
    """``rt`` (the bundle's export) against the bundle's registered weights on ``n`` random windows drawn afresh
    around the weights' normalisation (``mean + std * N(0, 1)`` per channel, contract units), and the manifest's
    h, decisions and heading parameters against the weights' config; a difference is a ``ValueError``."""
    weights = folder / WEIGHTS_DIR
    policy = checkpoint.load(weights)
    config = f"{WEIGHTS_DIR}/{checkpoint.CONFIG}"
    path = folder / MANIFEST
    said = {"h": manifest["h"], "decisions": manifest.get("decisions", {}).get("kind", "valve"),
            "heading_params": manifest["inputs"].get("heading_params")}
    truth = {"h": policy.h, "decisions": policy.decisions,
             "heading_params": _heading_params(policy) if policy.takes_heading else None}
    for key, value in truth.items():
        if not _same(said[key], value):
            raise ValueError(f"{path}: {key} {said[key]!r}, but the bundle's registered weights ({config}) say "
                             f"{value!r}; the manifest was altered: {REPULL}")
    seed = secrets.randbits(32)
    rng = np.random.default_rng(seed)
    mean, std = policy.obs_mean.cpu().numpy(), policy.obs_std.cpu().numpy()
    states = (mean + std * rng.standard_normal((n, policy.h, len(OBS_CHANNELS)))).astype(np.float32)
    file = folder / RUNTIMES[rt.kind][1]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a few hundred windows; no worker threads left spinning beside the control loop
    try:
        v = verify(policy, rt, states)
    except Exception as exc:  # a graph that loads but does not take the bundle's inputs (onnxruntime, TorchScript)
        raise ValueError(f"{file}: fails on the bundle's inputs ({type(exc).__name__}); {REPULL}") from None
    finally:
        torch.set_num_threads(threads)
    if not v.ok:
        raise ValueError(f"{file}: does not compute what the bundle's registered weights ({WEIGHTS_DIR}/"
                         f"{checkpoint.WEIGHTS}) compute: on {n} start-up states (seed {seed}) its codes agree on "
                         f"{v.code_agreement:.1%}, max logit difference {v.max_logit_diff:.2e} (tolerance "
                         f"{LOGIT_TOLERANCE:g}); the export was altered, or made by code whose policy differs: "
                         f"{REPULL}")
    return v


def _heading_params(policy: Policy) -> dict[str, float]:
    return {"steering_ratio": policy.steering_ratio, "wheelbase_m": policy.wheelbase_m}


def _same(a: object, b: object) -> bool:
    """Equal, floats to 1e-9 relative (a JSON round trip)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=1e-9)
    return a == b
