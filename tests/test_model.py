from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lfd_nemo import model as model_module
from lfd_nemo.model import (
    SpatialEncoder,
    autocast,
    bf16_supported,
    local_soft_argmax,
    mirror_mean_maps,
    pixels_to_z,
    soft_argmax,
    spatial_softmax,
    to_input,
    z_to_pixels,
)


@pytest.mark.parametrize(
    ("depth", "channels", "h", "w"), [(1, 4, 5, 7), (2, 8, 12, 16), (4, 16, 30, 40)]
)
def test_encoder_shapes(depth, channels, h, w):
    m = SpatialEncoder(depth, channels).eval()
    x = torch.randint(0, 256, (3, 3, h, w), dtype=torch.uint8)
    out = m(x)
    assert out.shape == (3, h, w) and out.dtype == torch.float32
    assert len(m.blocks) == depth


def _reference_features(m: SpatialEncoder, images: torch.Tensor) -> torch.Tensor:
    """The trunk as the modules spell it: batch norms unfolded, sums out of place."""
    x = m.stem((images.float() - m.mean) / m.std)
    for blk in m.blocks:
        y = torch.relu(blk.bn1(blk.conv1(x)))
        x = torch.relu(x + blk.bn2(blk.conv2(y)))
    return x


def test_trunk_trains_exactly_as_the_unfused_formula():
    # the in-place sums and ReLUs change no value and no gradient (bit for bit)
    torch.manual_seed(0)
    m = SpatialEncoder(2, 8).to(memory_format=torch.channels_last).train()
    x = to_input(torch.randint(0, 256, (4, 12, 16, 3), dtype=torch.uint8))
    grads = []
    for features in (m.features, lambda t: _reference_features(m, t)):
        m.zero_grad()
        out = features(x)
        (out * torch.linspace(-1, 1, out.numel()).view(out.shape)).sum().backward()
        trunk = [p for n, p in m.named_parameters() if not n.startswith("head")]
        grads.append((out.detach(), [p.grad.clone() for p in trunk]))
    (a, ga), (b, gb) = grads
    assert torch.equal(a, b)
    assert all(torch.equal(p, q) for p, q in zip(ga, gb, strict=True))


def test_eval_trunk_folds_batch_norm_into_the_convolutions():
    torch.manual_seed(0)
    m = SpatialEncoder(2, 8)
    with torch.no_grad():  # batch norms with statistics and affine parameters not the identity's
        for bn in [mod for mod in m.modules() if isinstance(mod, torch.nn.BatchNorm2d)]:
            bn.running_mean.uniform_(-1, 1)
            bn.running_var.uniform_(0.5, 2)
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.5, 0.5)
    m.eval()
    x = torch.randint(0, 256, (3, 3, 12, 16), dtype=torch.uint8)
    with torch.no_grad():
        folded = m.features(x, fold=True)
        torch.testing.assert_close(folded, _reference_features(m, x), atol=1e-4, rtol=1e-4)
        assert torch.equal(m.features(x), _reference_features(m, x))  # training's eval passes
        assert not torch.equal(folded, _reference_features(m.train(), x))  # not train mode's


def _random_batch_norms(m: SpatialEncoder) -> None:
    """Batch norms with statistics and affine parameters not the identity's."""
    with torch.no_grad():
        for bn in [mod for mod in m.modules() if isinstance(mod, torch.nn.BatchNorm2d)]:
            bn.running_mean.uniform_(-1, 1)
            bn.running_var.uniform_(0.5, 2)
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.5, 0.5)


@pytest.mark.parametrize(("h", "w", "half"), [(12, 16, 3), (13, 17, 3), (12, 16, 2)])
def test_half_blocks_run_at_half_size_and_the_map_at_full(h, w, half):
    torch.manual_seed(0)
    m = SpatialEncoder(3, 8, extent=True, half_blocks=half)
    _random_batch_norms(m)
    m.eval()
    seen = []
    for block in m.blocks:
        block.register_forward_hook(lambda mod, args, out: seen.append(tuple(out.shape[-2:])))
    x = torch.randint(0, 256, (3, 3, h, w), dtype=torch.uint8)
    with torch.no_grad():
        out, folded = m.features(x), m.features(x, fold=True)
        # the full-size features plus the half-size blocks', upsampled: written out
        full = m.blocks[: 3 - half](m.stem((x.float() - m.mean) / m.std))
        y = m.blocks[3 - half :](m.down(full))
        up = torch.nn.functional.interpolate(y, size=(h, w), mode="bilinear", align_corners=False)
        reference = torch.relu(full + up)
    half_size = ((h + 1) // 2, (w + 1) // 2)
    assert seen[:3] == [(h, w)] * (3 - half) + [half_size] * half
    assert out.shape == (3, 8, h, w) and m(x).shape == (3, h, w)
    torch.testing.assert_close(out, reference)
    torch.testing.assert_close(folded, out, atol=1e-4, rtol=1e-4)  # the stride-2 conv folds too
    with pytest.raises(ValueError, match="half_blocks"):
        SpatialEncoder(2, 8, half_blocks=3)


class _CountedPointwise:
    """`model._POINTWISE` with its calls counted (single convolutions, residual sums)."""

    def __init__(self, op):
        self.op, self.calls, self.sums = op, 0, 0

    def __call__(self, *args):
        self.calls += 1
        return self.op(*args)

    def binary(self, *args):
        self.sums += 1
        return self.op.binary(*args)


@pytest.mark.parametrize("half", [0, 2])
@pytest.mark.parametrize("frames", [1, 3])
def test_fused_eval_pass_equals_the_folded_one(half, frames, monkeypatch):
    # detection's convolutions run with their ReLUs (and residual sums) in oneDNN's kernels
    torch.manual_seed(0)
    m = SpatialEncoder(3, 8, extent=True, half_blocks=half)
    _random_batch_norms(m)
    m = m.eval().to(memory_format=torch.channels_last)
    x = to_input(torch.randint(0, 256, (frames, 13, 17, 3), dtype=torch.uint8))
    views = ((), (3,))
    if model_module._POINTWISE is None:
        pytest.skip("this torch's oneDNN has no fused convolution")
    counted = _CountedPointwise(model_module._POINTWISE)
    monkeypatch.setattr(model_module, "_POINTWISE", counted)
    with torch.no_grad():
        fused = mirror_mean_maps(m, x, views, True, channels_last=True, fuse=True)
        # per view: the stem, each block's first conv, the stride-2 conv, the extent head's
        # hidden layer; each block's second conv with its residual sum
        assert counted.calls == 2 * (1 + 3 + (half > 0) + 1) and counted.sums == 2 * 3
        monkeypatch.setattr(model_module, "_POINTWISE", None)  # a torch without them
        plain = mirror_mean_maps(m, x, views, True, channels_last=True, fuse=True)
        assert torch.equal(plain[0], mirror_mean_maps(m, x, views, True, channels_last=True)[0])
    # bit for bit on the development machine; other CPUs may round the sum differently
    for a, b in zip(fused, plain, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.filterwarnings("ignore:TF32 acceleration")  # torch.backends.mkldnn.flags
def test_only_fp32_channels_last_cpu_eval_passes_fuse():
    if model_module._POINTWISE is None:
        pytest.skip("this torch's oneDNN has no fused convolution")
    x = torch.zeros(2, 3, 4, 5)
    with torch.no_grad():
        assert not model_module.fused(x)  # not channels_last
        x = x.contiguous(memory_format=torch.channels_last)
        assert model_module.fused(x)
        assert not model_module.fused(x.bfloat16())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert not model_module.fused(x)  # bf16 keeps autocast's kernels
        with torch.backends.mkldnn.flags(enabled=False):
            assert not model_module.fused(x)  # oneDNN turned off by the user
    assert not model_module.fused(x)  # with gradients: the kernels have no backward
    m = SpatialEncoder(1, 4).to(memory_format=torch.channels_last).train()
    images = to_input(torch.randint(0, 256, (2, 6, 8, 3), dtype=torch.uint8))
    # training mode: fuse is ignored, the batch norms use the batch's statistics
    assert torch.equal(m.features(images, fold=True, fuse=True), m.features(images))


def test_spatial_softmax_sums_to_one():
    p = spatial_softmax(torch.randn(4, 6, 9))
    torch.testing.assert_close(p.sum(dim=(1, 2)), torch.ones(4))


def test_soft_argmax_one_hot_5x5():
    # all mass in row 1, column 3 of a 5x5 map: u = (2*3+1)/5 - 1 = 0.4, v = (2*1+1)/5 - 1 = -0.4
    p = torch.zeros(1, 5, 5)
    p[0, 1, 3] = 1.0
    torch.testing.assert_close(soft_argmax(p), torch.tensor([[0.4, -0.4]]))


def test_soft_argmax_two_peaks_lands_between():
    p = torch.zeros(1, 5, 5)
    p[0, 2, 0] = 0.5
    p[0, 2, 4] = 0.5
    torch.testing.assert_close(soft_argmax(p), torch.tensor([[0.0, 0.0]]))


def test_soft_argmax_uniform_is_centre():
    torch.testing.assert_close(soft_argmax(torch.full((1, 4, 6), 1 / 24)), torch.zeros(1, 2))


def test_local_soft_argmax_keeps_strongest_peak():
    logits = torch.full((1, 5, 9), -20.0)
    logits[0, 2, 0] = 5.0  # strongest
    logits[0, 2, 8] = 4.9
    z = local_soft_argmax(logits, radius=1)
    assert z[0, 0] < -0.7  # near column 0: u = 1/9 - 1 = -0.889
    gz = soft_argmax(spatial_softmax(logits))
    assert abs(float(gz[0, 0])) < 0.1  # the global mean sits between the peaks


def test_local_soft_argmax_hand_computed():
    # 1x5 map, peak at column 2; the radius-1 window holds columns 1..3 with weights 1, 2, 1
    # (the far columns, -50, are outside it anyway): mean column 2, u = 0
    logits = torch.tensor([[[-50.0, 0.0, math.log(2.0), 0.0, -50.0]]])
    z = local_soft_argmax(logits, radius=1)
    torch.testing.assert_close(z, torch.tensor([[0.0, 0.0]]))
    logits = torch.tensor([[[-50.0, 0.0, math.log(2.0), math.log(3.0), math.log(2.5)]]])
    z = local_soft_argmax(logits, radius=1)
    # argmax is column 3 (log 3): window columns 2..4 with weights 2, 3, 2.5
    col = (2 * 2 + 3 * 3 + 4 * 2.5) / 7.5
    torch.testing.assert_close(z[0, 0], torch.tensor((2 * col + 1) / 5 - 1))


def test_argmax_readout_is_hard():
    logits = torch.zeros(1, 4, 4)
    logits[0, 3, 1] = 1.0
    # column 1, row 3 of 4: u = 3/4 - 1, v = 7/4 - 1
    torch.testing.assert_close(local_soft_argmax(logits, 0), torch.tensor([[-0.25, 0.75]]))


@pytest.mark.parametrize(("w", "h"), [(320, 240), (768, 432), (5, 3), (1, 1)])
def test_pixel_round_trip_non_square(w, h):
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.5, [w - 0.5, h - 0.5], size=(20, 2))
    np.testing.assert_allclose(z_to_pixels(pixels_to_z(xy, (w, h)), (w, h)), xy, atol=1e-9)


@pytest.mark.parametrize(
    ("xy", "z"),
    [
        ((0, 0), (-1 + 1 / 320, -1 + 1 / 240)),
        ((319, 239), (1 - 1 / 320, 1 - 1 / 240)),
        ((159.5, 119.5), (0, 0)),
        ((-0.5, 239.5), (-1, 1)),
    ],
)
def test_pixel_centres(xy, z):
    np.testing.assert_allclose(pixels_to_z(np.array([xy]), (320, 240)), [z], atol=1e-12)


def test_cell_centre_maps_to_same_pixel_at_equal_size():
    # cell (row 2, col 5) of a 6x8 map is pixel (x=5, y=2) of a 8x6 frame
    p = torch.zeros(1, 6, 8)
    p[0, 2, 5] = 1
    np.testing.assert_allclose(z_to_pixels(soft_argmax(p), (8, 6)), [[5.0, 2.0]], atol=1e-6)
    # and of a 4x larger frame, the centre of the 4x4 block: x = 5*4 + 1.5, y = 2*4 + 1.5
    np.testing.assert_allclose(z_to_pixels(soft_argmax(p), (32, 24)), [[21.5, 9.5]], atol=1e-5)


def test_channels_last_input_matches_contiguous():
    m = SpatialEncoder(2, 8).eval()
    frames = np.random.default_rng(0).integers(0, 256, (2, 12, 16, 3), dtype=np.uint8)
    with torch.no_grad():
        a = m(to_input(frames, channels_last=True))
        b = m(to_input(frames, channels_last=False))
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


@pytest.mark.skipif(not bf16_supported(), reason="CPU without native bf16")
def test_bf16_agrees_with_fp32():
    torch.manual_seed(0)
    m = SpatialEncoder(4, 16).eval().to(memory_format=torch.channels_last)
    frames = np.random.default_rng(1).integers(0, 256, (8, 30, 40, 3), dtype=np.uint8)
    x = to_input(frames)
    with torch.no_grad():
        fp32 = m(x)
        with autocast("bf16"):
            bf16 = m(x)
    scale = fp32.abs().max()
    assert (bf16 - fp32).abs().max() < 0.05 * scale
    z32 = soft_argmax(spatial_softmax(fp32))
    z16 = soft_argmax(spatial_softmax(bf16))
    assert (z32 - z16).abs().max() < 0.02
