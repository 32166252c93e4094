from __future__ import annotations

import math

import pytest
import torch

from lfd_nemo.losses import nemo_losses, presence_loss, slowness_loss, variation_loss


def test_variation_hand_computed():
    z_a = torch.tensor([[0.0, 0.0], [0.5, 0.5]])
    z_b = torch.tensor([[0.3, 0.4], [0.5, 0.5]])  # distances 0.5 and 0
    expected = (math.exp(-10 * 0.5) + 1.0) / 2
    torch.testing.assert_close(variation_loss(z_a, z_b, beta=10.0), torch.tensor(expected))


def test_slowness_hand_computed():
    z_a = torch.tensor([[0.0, 0.0], [1.0, 1.0]])
    z_b = torch.tensor([[0.1, 0.0], [1.0, 1.2]])
    torch.testing.assert_close(slowness_loss(z_a, z_b), torch.tensor((0.01 + 0.04) / 2))


def test_presence_equal_maps_is_log2():
    pos = torch.zeros(1, 2, 2)
    neg = torch.zeros(1, 2, 2)
    torch.testing.assert_close(presence_loss(pos, neg), torch.tensor(math.log(2.0)))


def test_presence_hand_computed():
    # positive 2x2 map: one cell log 3, others 0 -> sum e^O = 3 + 3 = 6; negative zeros -> 4
    pos = torch.zeros(1, 2, 2)
    pos[0, 0, 1] = math.log(3.0)
    neg = torch.zeros(1, 2, 2)
    torch.testing.assert_close(presence_loss(pos, neg), torch.tensor(-math.log(6 / 10)))


def test_presence_averages_all_pairs():
    torch.manual_seed(0)
    pos, neg = torch.randn(3, 4, 5), torch.randn(2, 4, 5)
    brute = []
    for p in pos:
        for n in neg:
            q = p.exp().sum() / (p.exp().sum() + n.exp().sum())
            brute.append(-torch.log(q))
    torch.testing.assert_close(presence_loss(pos, neg), torch.stack(brute).mean())


def test_presence_is_stable_for_large_logits():
    pos = torch.full((1, 3, 3), 500.0)
    neg = torch.full((1, 3, 3), -500.0)
    assert float(presence_loss(pos, neg)) == pytest.approx(0.0, abs=1e-6)
    assert math.isfinite(float(presence_loss(neg, pos)))


def test_nemo_losses_weighted_sum():
    torch.manual_seed(1)
    z = [torch.rand(4, 2) * 2 - 1 for _ in range(4)]
    lp, ln = torch.randn(8, 3, 3), torch.randn(4, 3, 3)
    t = nemo_losses((z[0], z[1]), (z[2], z[3]), lp, ln, w_variation=2, w_slowness=10, w_presence=5)
    assert set(t) == {"variation", "slowness", "presence", "total"}
    torch.testing.assert_close(t["variation"], variation_loss(z[2], z[3]))
    torch.testing.assert_close(t["slowness"], slowness_loss(z[0], z[1]))
    torch.testing.assert_close(
        t["total"], 2 * t["variation"] + 10 * t["slowness"] + 5 * t["presence"]
    )


def test_nemo_losses_rejects_non_finite():
    z = torch.zeros(2, 2)
    bad = torch.zeros(4, 2, 2)
    bad[0, 0, 0] = float("nan")
    with pytest.raises(FloatingPointError, match="presence"):
        nemo_losses((z, z), (z, z), bad, torch.zeros(2, 2, 2))


def test_gradients_flow_with_noise():
    z_a = torch.zeros(3, 2, requires_grad=True)
    z_b = z_a + 1e-5 * torch.randn(3, 2)
    loss = variation_loss(z_a, z_b)
    loss.backward()
    assert torch.isfinite(z_a.grad).all()
