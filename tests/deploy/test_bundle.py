"""Exports equal the torch policy on recorded states, or no bundle is written; bundles refuse tampering."""

import json

import numpy as np
import pytest
import torch

from pipeline.deploy import bundle as bundle_mod
from pipeline.deploy.bundle import LOGIT_TOLERANCE, MANIFEST, load_bundle, verify, write_bundle
from tests.conftest import DBC, SIGNALS


def test_bundle_holds_both_exports_verified_on_recorded_states(bundle, policy, states):
    m = json.loads((bundle / MANIFEST).read_text())
    assert {"policy.ts", "policy.onnx", "normalisation.json", DBC.name, SIGNALS.name} <= set(m["sha256"])
    assert m["h"] == 20 and m["valve_codes"] == {"hold": 0, "increase": 1, "decrease": 2, "no_control": 3}
    assert m["parameters"] == sum(p.numel() for p in policy.actor.parameters())
    assert {v["runtime"] for v in m["verification"]} == {"onnx", "torchscript"}
    for v in m["verification"]:
        assert v["ok"] and v["n_states"] == len(states) == 2000 and v["code_agreement"] == 1.0
        assert v["max_logit_diff"] <= LOGIT_TOLERANCE and v["n_ties"] >= 0
    assert m["provenance"]["version"] == m["registered"]["version"] == 1 and m["provenance"]["dataset_digest"] == "abc"
    assert {"registered/policy.pt", "registered/config.json"} <= set(m["sha256"])


@pytest.mark.parametrize("runtime", ["onnx", "torchscript"])
def test_runtimes_act_like_the_torch_policy(bundle, policy, states, runtime):
    _, rt = load_bundle(bundle, runtime)
    assert np.array_equal(rt.act(states[:300]), policy.act(states[:300]))
    assert rt.act(states[:1]).shape == (1, 4) and rt.act(states[:1]).dtype == np.int64  # batch 1, as onboard
    v = verify(policy, rt, states[:100])
    assert v.ok and v.runtime == runtime


def test_a_disagreeing_export_is_refused_and_nothing_is_written(tmp_path, policy, states, monkeypatch):
    monkeypatch.setattr(bundle_mod, "LOGIT_TOLERANCE", -1.0)  # a tolerance no export can meet
    out = tmp_path / "b"
    with pytest.raises(ValueError, match="refusing to write the bundle: onnx"):
        write_bundle(policy, out, states, DBC, SIGNALS, {})
    assert not out.exists() and not list(tmp_path.iterdir())
    with pytest.raises(ValueError, match="verification states"):
        write_bundle(policy, out, states[:, :5], DBC, SIGNALS, {})


def test_a_modified_bundle_is_refused(bundle, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(bundle, copy)
    load_bundle(copy)  # intact: loads
    with (copy / "policy.onnx").open("ab") as f:
        f.write(b"\0")
    with pytest.raises(ValueError, match="SHA-256"):
        load_bundle(copy)
    with pytest.raises(FileNotFoundError, match="reinvbc pull"):
        load_bundle(tmp_path / "none")
    with pytest.raises(ValueError, match="runtime"):
        load_bundle(bundle, "tflite")


def test_nan_input_gives_non_finite_logits(bundle):
    _, rt = load_bundle(bundle)
    w = np.zeros((1, 20, 18), np.float32)
    w[0, -1, 0] = np.nan
    assert not np.all(np.isfinite(rt.logits(w)))
    assert torch.isfinite(torch.as_tensor(rt.logits(np.zeros((1, 20, 18), np.float32)))).all()


class ShiftedRuntime:
    """Another runtime's view of the same policy: the torch logits with ``shift`` added to every wheel's code 1."""

    kind = "onnx"

    def __init__(self, policy, shift: float) -> None:
        self.policy, self.shift = policy, shift

    def logits(self, states: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
        with torch.no_grad():
            out = self.policy.actor(self.policy.state(torch.as_tensor(states, dtype=torch.float32))).numpy()
        out[..., 1] += self.shift
        return out


def test_near_ties_may_take_either_code_but_decided_states_may_not(policy, states):
    # the slip-band actor's increase and hold logits meet at v - w = 3 km/h: put wheel fl exactly there
    tied = states[:50].copy()
    tied[:, -1, 1] = tied[:, -1, 0] - 3.0
    with torch.no_grad():
        ref = policy.actor(policy.state(torch.as_tensor(tied))).numpy()
    assert np.all(np.abs(ref[:, 0, 1] - ref[:, 0, 0]) < LOGIT_TOLERANCE / 4)
    small = ShiftedRuntime(policy, LOGIT_TOLERANCE / 2)  # float rounding: flips the tied wheel to increase
    flips = small.logits(tied).argmax(-1) != ref.argmax(-1)
    assert flips[:, 0].sum() >= 10 and not flips[:, 1:].any()  # naive code agreement would refuse the export
    v = verify(policy, small, np.concatenate([tied, states[:200]]))
    assert v.ok and v.n_ties >= 50
    big = verify(policy, ShiftedRuntime(policy, 0.5), states[:200])  # a real difference: refused
    assert not big.ok and big.max_logit_diff == pytest.approx(0.5, abs=1e-6)


@pytest.mark.parametrize("net", ["joint", "wheel"])  # nets.NETS: the wheel network's views are in the graph too
def test_exports_compute_the_slip_features_of_the_torch_policy(tmp_path, policy, states, net):
    from pipeline.policy.act import Policy
    from pipeline.policy.features import PER_STEP, state_dim
    from tests.actors import random_actor

    torch.manual_seed(0)
    trained_like = Policy(random_actor(state_dim(policy.h), (16,), net).eval(), policy.obs_mean, policy.obs_std,
                          policy.h)
    x = trained_like.state(torch.as_tensor(states[:200])).view(200, policy.h, PER_STEP)
    no_slip = x.clone()
    no_slip[..., -4:] = 0.0
    with torch.no_grad():  # the slip inputs move this actor's logits: an export without them would disagree
        assert (trained_like.actor(x.flatten(1)) - trained_like.actor(no_slip.flatten(1))).abs().max() > 0.01
    m = write_bundle(trained_like, tmp_path / "b", states, DBC, SIGNALS, {})
    assert all(v["ok"] and v["code_agreement"] == 1.0 for v in m["verification"])
    norm = json.loads((tmp_path / "b" / "normalisation.json").read_text())
    assert len(norm["input"]["per_step"]) == PER_STEP and "1 - w_fl / v" in norm["input"]["per_step"][18]


@pytest.mark.parametrize("decisions,heading",
                         [("slip", False), ("slip", True), ("slip_yaw", False), ("slip_yaw", True)])
def test_slip_decisions_export_with_their_inner_loop(tmp_path, policy, states, decisions, heading):
    """A policy whose choices are slip targets: the exports hold the inner loop (``policy/decisions.py``; with
    ``slip_yaw`` its yaw guard too), so their codes are the torch policy's valve codes, not its choice indices; a
    policy whose codes depend on the heading error (a heading actor, or the yaw guard of ``slip_yaw`` even with an
    actor that does not take it: ``Policy.takes_heading``) exports it as a second input. The bundle and the saved
    policy say so."""
    from pipeline.policy import checkpoint
    from pipeline.policy.act import Policy
    from pipeline.policy.features import state_dim
    from tests.actors import random_actor

    torch.manual_seed(1)
    slip_pol = Policy(random_actor(state_dim(policy.h, heading), (16,)).eval(), policy.obs_mean, policy.obs_std,
                      policy.h, decisions, heading)
    assert slip_pol.takes_heading == (heading or decisions == "slip_yaw")
    w = torch.as_tensor(states[:500])
    psi = np.linspace(-0.2, 0.2, 500).astype(np.float32) if slip_pol.takes_heading else None
    codes = slip_pol.act(w, psi)
    with torch.no_grad():
        choices = slip_pol.actor(slip_pol.state(w, None if psi is None else torch.from_numpy(psi))).argmax(-1).numpy()
    assert (codes != choices).any() and set(np.unique(codes)) > {0}
    if slip_pol.takes_heading:  # the heading error matters (actor or guard): an export without it would disagree
        assert (slip_pol.act(w) != codes).any()
    if decisions == "slip_yaw":  # the recorded windows hold turning cars: the guard changes some of the codes
        unguarded = Policy(slip_pol.actor, policy.obs_mean, policy.obs_std, policy.h, "slip", heading)
        assert (unguarded.act(w, psi) != codes).any()
    m = write_bundle(slip_pol, tmp_path / "b", states, DBC, SIGNALS, {})
    assert m["decisions"]["kind"] == decisions and all(v["ok"] for v in m["verification"])
    assert ("yaw_guard" in m["decisions"]) == (decisions == "slip_yaw")
    assert ("heading" in m["inputs"]) == slip_pol.takes_heading
    for kind in ("onnx", "torchscript"):
        rt = load_bundle(tmp_path / "b", kind)[1]
        assert rt.takes_heading == slip_pol.takes_heading and np.array_equal(rt.act(states[:500], psi), codes)
        if slip_pol.takes_heading:  # the export's heading input reaches the codes, as the torch policy's does
            assert np.array_equal(rt.act(states[:500]), slip_pol.act(w))
    checkpoint.save(slip_pol, tmp_path / "p", (16,))
    back = checkpoint.load(tmp_path / "p")
    assert (back.decisions, back.heading) == (decisions, heading) and np.array_equal(back.act(w, psi), codes)


def test_a_slip_yaw_bundle_exported_before_its_guard_took_the_heading_error_is_refused(tmp_path, policy, states):
    """Before b2d11b5 only a heading actor made the exports take the heading error: such a ``slip_yaw`` bundle
    verifies against the guard of then and would brake with it, silently; ``load_bundle`` refuses it, saying what
    to do."""
    from pipeline.policy.act import Policy
    from pipeline.policy.features import state_dim
    from tests.actors import random_actor

    class ExportedBeforeHeadingGuard(Policy):  # the policy of then: the heading error only for a heading actor
        @property
        def takes_heading(self) -> bool:
            return self.heading

    torch.manual_seed(2)
    old = ExportedBeforeHeadingGuard(random_actor(state_dim(policy.h), (16,)).eval(), policy.obs_mean,
                                     policy.obs_std, policy.h, "slip_yaw")
    m = write_bundle(old, tmp_path / "b", states[:200], DBC, SIGNALS, {})
    assert m["decisions"]["kind"] == "slip_yaw" and "heading" not in m["inputs"]
    for kind in ("onnx", "torchscript"):
        with pytest.raises(ValueError, match=r"slip_yaw export without the heading input.*re-export it") as err:
            load_bundle(tmp_path / "b", kind)
        assert "\n" not in str(err.value)
