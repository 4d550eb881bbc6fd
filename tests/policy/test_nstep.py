"""n-step transitions from batched roll-outs equal the sums written out by hand, per episode and across resets."""

import pytest
import torch

from pipeline.policy.nstep import NStep

GAMMA = 0.9


def brute_force(rewards, ends, n):
    """Per step t of one env: (t, k, return, t_next, terminal) with episodes split at ``ends`` (t: kind)."""
    out = []
    for t in range(len(rewards)):
        ret = 0.0
        for k, j in enumerate(range(t, len(rewards)), start=1):
            ret += GAMMA ** (k - 1) * rewards[j]
            if j in ends or k == n:
                out.append((t, k, ret, j, ends.get(j) == "terminal"))
                break
    return out


@pytest.mark.parametrize("n", [1, 3, 5])
def test_nstep_returns_match_the_written_out_sums(n):
    steps = 17
    torch.manual_seed(0)
    r = torch.randn(steps, 2)
    ends = [{4: "terminal", 11: "truncated"}, {8: "truncated", 9: "terminal"}]  # env 1: a 1-step episode too
    acc = NStep(n, GAMMA)
    got = {0: [], 1: []}
    for t in range(steps):
        term = torch.tensor([ends[e].get(t) == "terminal" for e in range(2)])
        trunc = torch.tensor([ends[e].get(t) == "truncated" for e in range(2)])
        s = torch.tensor([[t, e] for e in range(2)], dtype=torch.float32)  # state = (step, env)
        out = acc.push(s, torch.tensor([t, t]), r[t], s + torch.tensor([1.0, 0.0]), term, trunc)
        if out is not None:
            for s_i, a_i, ret, s2, d, g in zip(*out, strict=True):
                got[int(s_i[1])].append((int(a_i), round(float(g), 6), round(float(ret), 5), int(s2[0]) - 1,
                                         bool(d)))
    for e in range(2):
        want = [(t, round(GAMMA ** k, 6), round(ret, 5), j, d)
                for t, k, ret, j, d in brute_force(r[:, e].tolist(), ends[e], n)
                if t + k <= steps and (k == n or j in ends[e])]  # the last steps are still pending
        assert sorted(got[e]) == sorted(want)


def test_n_must_be_positive():
    with pytest.raises(ValueError, match="n >= 1"):
        NStep(0, 0.9)
