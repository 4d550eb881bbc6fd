"""Hostile bundles, registries and checkpoints (issue 24, integrity): each is refused with one line naming the
file, or accepted with `--unverified` and a warning; the registered bundle still runs. A real MLflow registry
(sqlite in a temp dir) holding a real policy, real exports, the real CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch

from pipeline import tracking
from pipeline.canbus.dbc import file_sha256
from pipeline.cli import main
from pipeline.deploy.bundle import MANIFEST, WEIGHTS_DIR, load_bundle, write_bundle
from pipeline.deploy.export import export_onnx, export_torchscript
from pipeline.deploy.pull import pull
from pipeline.deploy.registry import NotPromotedWarning
from pipeline.policy import checkpoint
from pipeline.policy.act import Policy
from pipeline.stages.train_policy import REGISTERED_MODEL
from tests.conftest import DBC, SIGNALS
from tests.deploy.conftest import fresh_store, register, slip_band_policy


@pytest.fixture(scope="module")
def policy(episodes) -> Policy:
    train = episodes[0]
    valid = torch.cat([train.obs[i, : int(n)] for i, n in enumerate(train.length)])
    return slip_band_policy(valid.mean(0), valid.std(0) + 1e-3)


@pytest.fixture(scope="module")
def registry(tmp_path_factory, policy, dataset) -> Path:
    """A registry root with the policy as version 1 and ``root/bundle`` pulled from it."""
    root = fresh_store(tmp_path_factory.mktemp("hostile_registry"), tmp_path_factory)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("REINVBC_HOME", str(root))
        version = register(root, policy)
        with pytest.warns(NotPromotedWarning, match="never evaluated"):  # a registered, never evaluated version
            pull(root / "bundle", None, version, dataset, SIGNALS, 200, force=True)
    return root


@pytest.fixture
def home(registry, monkeypatch) -> Path:
    """Run where the registry is (as `reinvbc control` in the project's folder)."""
    monkeypatch.setenv("REINVBC_HOME", str(registry))
    return registry


@pytest.fixture
def copy(registry, tmp_path) -> Path:
    """A copy of the pulled bundle to tamper with."""
    return Path(shutil.copytree(registry / "bundle", tmp_path / "b"))


def corrupted(policy: Policy, seed: int = 0, scale: float = 0.5) -> Policy:
    """The policy with noise of std ``scale`` on every actor weight: corrupted weights (at 0.5 the issue's SIL run
    stopped in 12 m, 127 deg)."""
    torch.manual_seed(seed)
    bad = policy.frozen()
    with torch.no_grad():
        for p in bad.actor.parameters():
            p.add_(torch.randn_like(p) * scale)
    return bad


def edit(folder: Path, change) -> None:
    """Apply ``change(manifest)`` to the bundle's ``bundle.json`` (the manifest is not hashed: an attacker can)."""
    m = json.loads((folder / MANIFEST).read_text())
    change(m)
    (folder / MANIFEST).write_text(json.dumps(m))


def rehash(folder: Path, *names: str) -> None:
    """Recompute the manifest's hashes of ``names`` (and the registered record's, for the weights)."""
    def change(m: dict) -> None:
        for n in names:
            m["sha256"][n] = file_sha256(folder / n)
        m["registered"].update(checkpoint.digests(folder / WEIGHTS_DIR))
    edit(folder, change)


def cli(capsys, argv: list[str]) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, argv: list[str], *fragments: str) -> str:
    """``argv`` exits 2 with one error line holding every fragment, no traceback; returns the line."""
    code, _, err = cli(capsys, argv)
    lines = [ln for ln in err.splitlines() if ": error: " in ln]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def control(bundle: Path, *extra: str) -> list[str]:
    return ["control", "--bundle", str(bundle), "--interface", "virtual", "--channel", "hostile-bundles",
            "--duration", "0.04", "--json", *extra]


def test_the_pulled_bundle_is_traced_and_runs(home, capsys):
    """The good path: pull recorded the version's hashes, which are the registry's tags; control traces it."""
    m = json.loads((home / "bundle" / MANIFEST).read_text())
    tracking.configure()
    tags = mlflow.MlflowClient().get_model_version(REGISTERED_MODEL, "1").tags
    assert m["registered"] == {"model": REGISTERED_MODEL, "version": 1, "weights_sha256": tags["weights_sha256"],
                               "config_sha256": tags["config_sha256"]}
    assert tags["weights_sha256"] == file_sha256(home / "bundle" / WEIGHTS_DIR / checkpoint.WEIGHTS)
    code, out, err = cli(capsys, control(home / "bundle"))
    assert code == 0 and "WARNING" not in err, err
    summary = json.loads(out)
    assert summary["bundle"] == {"registered": f"{REGISTERED_MODEL} version 1", "unverified": None}
    assert summary["cycles"] == 2


@pytest.mark.parametrize("case,fragment", [
    ("empty_sha256", "{first}: in the bundle but not hashed in bundle.json"),
    ("unlisted", "policy.ts: in the bundle but not hashed in bundle.json"),
    ("extra_file", "notes.txt: in the bundle but not hashed in bundle.json"),
    ("listed_absent", "normalisation.json: listed in bundle.json but not in the bundle"),
    ("cut_manifest", "bundle.json: not valid JSON (line 1, column"),
    ("no_sha256_key", "bundle.json: no 'sha256' key"),
    ("changed_file", "signals.yaml: SHA-256 differs from bundle.json"),
    ("broken_onnx", "policy.onnx: not an ONNX model onnxruntime can load (InvalidProtobuf)"),
    ("h_altered", "bundle.json: h 10, but the bundle's registered weights (registered/config.json) say 20"),
    ("heading_params_added", "bundle.json: heading_params {'steering_ratio': 99.0"),
])
def test_a_damaged_or_incomplete_bundle_is_refused_naming_the_file(home, copy, capsys, case, fragment):
    if case == "empty_sha256":
        edit(copy, lambda m: m.update(sha256={}))
    elif case == "unlisted":
        edit(copy, lambda m: m["sha256"].pop("policy.ts"))
    elif case == "extra_file":
        (copy / "notes.txt").write_text("hello")
    elif case == "listed_absent":
        (copy / "normalisation.json").unlink()
    elif case == "cut_manifest":
        text = (copy / MANIFEST).read_text()
        (copy / MANIFEST).write_text(text[: len(text) // 3].replace("\n", " "))
    elif case == "no_sha256_key":
        edit(copy, lambda m: m.pop("sha256"))
    elif case == "changed_file":
        with (copy / "signals.yaml").open("a") as f:
            f.write("\n# edited\n")
    elif case == "broken_onnx":
        (copy / "policy.onnx").write_bytes(b"\x08\x07garbage" * 100)
        rehash(copy, "policy.onnx")
    elif case == "h_altered":
        edit(copy, lambda m: m.update(h=10))
    elif case == "heading_params_added":
        edit(copy, lambda m: m["inputs"].update(heading_params={"steering_ratio": 99.0, "wheelbase_m": 1.0}))
    fragment = fragment.replace("{first}", min(p.relative_to(copy).as_posix() for p in copy.rglob("*")
                                               if p.is_file() and p.name != "bundle.json"))
    line = refused(capsys, control(copy), fragment)
    assert str(copy) in line  # names the bundle's file
    assert refused(capsys, control(copy, "--unverified"), fragment)  # not a trace question: --unverified can't help
    assert (copy / DBC.name).is_file()  # nothing of the bundle removed


@pytest.mark.parametrize("runtime", ["onnx", "torchscript"])
def test_an_export_altered_and_rehashed_is_refused_against_the_registered_weights(home, copy, policy, capsys,
                                                                                  runtime):
    """Corrupted weights exported over the bundle's export, its hash recomputed in bundle.json: the manifest agrees,
    but the export no longer computes what the registered weights compute (at every start, on fresh windows)."""
    bad = corrupted(policy)
    name = {"onnx": "policy.onnx", "torchscript": "policy.ts"}[runtime]
    (export_onnx if runtime == "onnx" else export_torchscript)(bad, copy / name)
    rehash(copy, name)
    fragment = f"{copy / name}: does not compute what the bundle's registered weights (registered/policy.pt) compute"
    refused(capsys, control(copy, "--runtime", runtime), fragment, "start-up states")
    refused(capsys, ["sil", "--bundle", str(copy), "--runtime", runtime], fragment)
    refused(capsys, control(copy, "--runtime", runtime, "--unverified"), fragment)


def test_weights_swapped_with_their_exports_are_not_the_registered_ones(home, copy, policy, capsys):
    """Everything in the bundle consistent — corrupted weights, their exports, every hash recomputed — but the
    registry's tag names other weights: refused; with --unverified it runs, loudly."""
    # other weights, not wild ones: at 0.5 the logits grow so large that the ONNX export's float32 rounding can pass
    # the runtimes' 1e-3 tolerance and refuse the --unverified run below for a reason this test is not about
    bad = corrupted(policy, seed=1, scale=0.1)
    checkpoint.save(bad, copy / WEIGHTS_DIR, (8, 8))
    export_onnx(bad, copy / "policy.onnx")
    export_torchscript(bad, copy / "policy.ts")
    rehash(copy, "policy.onnx", "policy.ts", f"{WEIGHTS_DIR}/policy.pt", f"{WEIGHTS_DIR}/config.json")
    load_bundle(copy)  # intact in itself
    refused(capsys, control(copy), f"{copy / WEIGHTS_DIR / 'policy.pt'}: SHA-256 differs from the weights_sha256 of "
            f"{REGISTERED_MODEL} version 1 in the registry", "refused: pass --unverified")
    code, out, err = cli(capsys, control(copy, "--unverified"))
    assert code == 0 and "reinvbc control: WARNING: UNVERIFIED: " in err and "differs from the weights_sha256" in err
    assert "differs from the weights_sha256" in json.loads(out)["bundle"]["unverified"]


@pytest.mark.parametrize("case,fragment", [
    ("no_registry", "no registry at"),
    ("version_missing", f"has no {REGISTERED_MODEL} version 99"),
    ("record_inconsistent", "bundle.json: 'registered' weights_sha256 differs from the SHA-256 of "
                            "registered/policy.pt"),
])
def test_a_bundle_that_cannot_be_traced_is_refused_unless_unverified(home, copy, tmp_path, monkeypatch, capsys,
                                                                    case, fragment):
    if case == "no_registry":
        monkeypatch.setenv("REINVBC_HOME", str(tmp_path / "elsewhere"))
    elif case == "version_missing":
        edit(copy, lambda m: m["registered"].update(version=99))
    elif case == "record_inconsistent":
        edit(copy, lambda m: m["registered"].update(weights_sha256="0" * 64))
    refused(capsys, control(copy), fragment, "refused: pass --unverified to use it anyway")
    code, out, err = cli(capsys, control(copy, "--unverified"))
    warning = [ln for ln in err.splitlines() if ln.startswith("reinvbc control: WARNING: UNVERIFIED: ")]
    assert code == 0 and len(warning) == 1 and fragment in warning[0], err
    assert json.loads(out)["bundle"]["registered"] is None and fragment in json.loads(out)["bundle"]["unverified"]
    assert not (tmp_path / "elsewhere" / "mlflow.db").exists()  # tracing creates no registry


def test_a_pulled_bundle_without_its_weights_is_refused_even_unverified(home, copy, capsys):
    """Taking ``registered/`` out (and its hashes) would leave an export nothing checks: refused, --unverified too."""
    shutil.rmtree(copy / WEIGHTS_DIR)
    edit(copy, lambda m: [m["sha256"].pop(f"{WEIGHTS_DIR}/{n}") for n in ("policy.pt", "config.json")])
    for extra in ((), ("--unverified",)):
        refused(capsys, control(copy, *extra), f"{copy / WEIGHTS_DIR}: the registered weights of this pulled bundle "
                                               "are missing, so its export cannot be checked")


@pytest.mark.parametrize("name", ["signals.yaml", "reinvbc_testcar.dbc"])
def test_a_dbc_or_map_changed_and_rehashed_after_the_pull_is_refused(home, copy, capsys, name):
    """The car's DBC and signal map are hashed in bundle.json, and pull anchors that manifest on the version
    (tag ``bundle_sha256.<hash>``): a file changed and re-hashed changes the manifest, which the registry never saw."""
    target = copy / name
    target.write_text(target.read_text() + "\n")  # any change: a factor, a bit layout, a comment
    rehash(copy, name)
    refused(capsys, control(copy), f"{copy / MANIFEST}: not the manifest `reinvbc pull` wrote for {REGISTERED_MODEL} "
                                   "version 1", "refused: pass --unverified to use it anyway")
    code, _, err = cli(capsys, control(copy, "--unverified"))
    assert code == 0 and "WARNING: UNVERIFIED: " in err


def test_a_bundle_written_outside_pull_is_refused_by_sil_unless_unverified(home, tmp_path, policy, capsys):
    out = tmp_path / "adhoc"
    write_bundle(policy, out, np.zeros((8, 20, 18), np.float32) + 1.0, DBC, SIGNALS, {})
    refused(capsys, ["sil", "--bundle", str(out)], f"{out / MANIFEST}: names no registered model and version")
    code, stdout, err = cli(capsys, ["sil", "--bundle", str(out), "--unverified"])
    assert code == 0 and "over the bus" in stdout and "reinvbc sil: WARNING: UNVERIFIED: " in err


def _artefact_weights(root: Path, sha: str) -> list[Path]:
    """The registry's stored copies of the weights with hash ``sha``."""
    return [p for p in (root / "mlruns").rglob(checkpoint.WEIGHTS) if file_sha256(p) == sha]


def test_bit_flipped_weights_in_the_registry_are_refused_by_pull(home, dataset, policy, tmp_path, capsys):
    """A bit flipped in the registry's policy.pt still loads (exporting it would give two agreeing exports of
    corrupted weights); pull compares it with the hash recorded at registration and refuses it."""
    tracking.configure()
    tag = mlflow.MlflowClient().get_model_version(REGISTERED_MODEL, "1").tags["weights_sha256"]
    stored = _artefact_weights(home, tag)
    assert stored
    original = [p.read_bytes() for p in stored]
    mean = policy.obs_mean.numpy().astype(np.float32).tobytes()
    try:
        for p, data in zip(stored, original, strict=True):
            at = data.index(mean) + 2  # inside the obs_mean tensor's bytes
            p.write_bytes(data[:at] + bytes([data[at] ^ 0x40]) + data[at + 1:])
        flipped = checkpoint.load(stored[0].parent)  # loads: only the hash tells
        assert not torch.equal(flipped.obs_mean, policy.obs_mean)
        out = Path(shutil.copytree(home / "bundle", tmp_path / "out"))  # the bundle pulled before the damage
        before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
        argv = ["pull", "--version", "1", "--out", str(out), "--decoded", str(dataset), "--signals", str(SIGNALS),
                "--states", "100", "--force"]
        refused(capsys, argv, f"models:/{REGISTERED_MODEL}/1/", "/policy.pt: SHA-256",
                f"differs from the weights_sha256 ({tag[:12]}...) recorded when {REGISTERED_MODEL} version 1 was "
                "registered: the registry's copy is corrupt or was modified", "refused: pass --unverified")
        assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # the earlier bundle kept
        code, _, err = cli(capsys, [*argv, "--unverified"])
        assert code == 0 and "reinvbc pull: WARNING: UNVERIFIED: " in err
        m = json.loads((out / MANIFEST).read_text())
        assert m["registered"]["weights_sha256"] != tag  # the bundle says what it holds, and that it is unchecked
        assert "differs from the weights_sha256" in m["provenance"]["pulled_unverified"]
        refused(capsys, control(out), "registered/policy.pt: SHA-256 differs from the weights_sha256 "
                f"of {REGISTERED_MODEL} version 1 in the registry")
    finally:
        for p, data in zip(stored, original, strict=True):
            p.write_bytes(data)


def test_a_version_registered_without_hashes_is_refused_by_pull_unless_unverified(home, dataset, tmp_path, capsys):
    tracking.configure()
    client = mlflow.MlflowClient()
    old = mlflow.register_model(client.get_model_version(REGISTERED_MODEL, "1").source, REGISTERED_MODEL)
    assert "weights_sha256" not in old.tags  # as versions registered before the hashes were
    argv = ["pull", "--version", str(old.version), "--out", str(tmp_path / "out"), "--decoded", str(dataset),
            "--signals", str(SIGNALS), "--states", "100", "--force"]
    refused(capsys, argv, f"{REGISTERED_MODEL} version {old.version} records no weights_sha256 (registered before "
            "the hashes were recorded)")
    assert not (tmp_path / "out").exists()
    code, _, err = cli(capsys, [*argv, "--unverified"])
    assert code == 0 and "reinvbc pull: WARNING: UNVERIFIED: " in err and (tmp_path / "out" / MANIFEST).is_file()
    refused(capsys, control(tmp_path / "out"), f"{REGISTERED_MODEL} version {old.version} records no weights_sha256")


class Payload:
    """Pickled, it asks the loader to create ``marker``: what a malicious policy.pt would run instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.mark.parametrize("case,fragment", [
    ("truncated", "policy.pt: not a readable torch tensor file: cut short, damaged or of another format"),
    ("empty", "policy.pt: not a readable torch tensor file: cut short"),
    ("pickle_payload", "policy.pt: holds pickled objects other than tensors; refused unread"),
    ("not_a_dict", "policy.pt: not a policy's tensors"),
    ("cut_config", "config.json: not valid JSON (Expecting"),
])
def test_a_damaged_checkpoint_is_one_line_naming_the_file(home, copy, policy, tmp_path, capsys, case, fragment):
    """In a policy folder (`reinvbc simulate --policy`) and in a bundle whose manifest was re-hashed over it."""
    folder = checkpoint.save(policy, tmp_path / "policy", (8, 8))
    marker = tmp_path / "payload-ran"
    for target in (folder, copy / WEIGHTS_DIR):
        weights, config = target / checkpoint.WEIGHTS, target / checkpoint.CONFIG
        if case == "truncated":
            weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
        elif case == "empty":
            weights.write_bytes(b"")
        elif case == "pickle_payload":
            torch.save({"obs_mean": Payload(marker), "obs_std": policy.obs_std}, weights)
        elif case == "not_a_dict":
            torch.save([policy.obs_mean], weights)
        elif case == "cut_config":
            config.write_text(config.read_text()[:40])
    refused(capsys, ["simulate", "--scenario", "high_adhesion_straight", "--policy", str(folder)],
            f"{folder}/{fragment}")
    rehash(copy, f"{WEIGHTS_DIR}/policy.pt", f"{WEIGHTS_DIR}/config.json")  # the manifest agrees with the damage
    refused(capsys, control(copy), f"{copy / WEIGHTS_DIR}/{fragment}")
    assert not marker.exists()  # the payload never ran
