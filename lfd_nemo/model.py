"""The spatial encoder of NEMO (paper section III-A), its readouts, and the coordinate boundary.

The network maps an RGB image to one logit map of the same size (by default no striding, no
pooling); a spatial softmax turns it into a distribution over the object's location, its mean
(the soft-argmax) is the location and its maximum logit the confidence.

Coordinates: inside the network a location is ``z = (u, v) in [-1, 1]^2``, ``u`` horizontal,
``v`` vertical, pixel-centre aligned: cell ``j`` of ``w`` columns has ``u = (2 j + 1) / w - 1``.
`z_to_pixels` / `pixels_to_z` (defined in `lfd_nemo.coords`, imported here) are the one place
where ``z`` meets original-frame pixels (``x`` = column, ``y`` = row, origin at the centre of
the top-left pixel).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lfd_nemo.coords import box_to_pixels, pixels_to_z, z_to_pixels  # noqa: F401 (re-exported)
from lfd_nemo.malloc import keep_freed_memory

logger = logging.getLogger(__name__)


def fused(x: torch.Tensor) -> bool:
    """Whether an eval pass on `x` can run `conv_bn_relu`'s fused oneDNN kernels: a float32
    channels_last CPU tensor outside autocast (bf16 keeps autocast's kernels), without
    gradients (the kernels have no backward), in a torch whose oneDNN has them and is on
    (``torch.backends.mkldnn.enabled``)."""
    return (
        _POINTWISE is not None
        and torch.backends.mkldnn.enabled
        and not torch.is_grad_enabled()
        and x.device.type == "cpu"
        and x.dtype == torch.float32
        and not torch.is_autocast_enabled("cpu")
        and x.is_contiguous(memory_format=torch.channels_last)
    )


def _pointwise() -> Any:
    """oneDNN's fused convolution op, or None where this torch lacks it or it fails on a
    one-pixel probe (a CPU or build without it)."""
    if not torch.backends.mkldnn.is_available():
        return None
    try:
        op = torch.ops.mkldnn._convolution_pointwise
        x = torch.ones(1, 1, 1, 1).contiguous(memory_format=torch.channels_last)
        w = torch.ones(1, 1, 1, 1).contiguous(memory_format=torch.channels_last)
        one = [1, 1]
        y = op.binary(x, x, w, torch.zeros(1), [0, 0], one, one, 1, "add", None, "relu", [None], "")
        ok = float(op(x, w, torch.zeros(1), [0, 0], one, one, 1, "relu", [None], "")) == 1.0
        return op if ok and float(y) == 2.0 else None
    except (AttributeError, RuntimeError):
        return None


_POINTWISE = _pointwise()  # oneDNN's convolution with a fused ReLU / residual sum and ReLU


def _folded(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """The weight and bias of ``conv`` with the eval-mode batch norm ``bn`` folded in."""
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)  # (C,)
    return conv.weight * scale.view(-1, 1, 1, 1), bn.bias - bn.running_mean * scale


def conv_bn_relu(
    conv: nn.Conv2d, bn: nn.BatchNorm2d, x: torch.Tensor, residual: torch.Tensor | None = None
) -> torch.Tensor:
    """``relu(bn(conv(x)) + residual)`` (``residual`` None: no sum) in eval mode, the batch
    norm folded (`conv_bn`), in one oneDNN kernel: the ReLU and the sum are applied to the
    convolution's output as it is written, not in passes of their own over the
    activations. Only where `fused` says so; the same values as the separate ops up to
    float rounding (`tests/test_model.py`: within 1e-5). On the fp32 development machine
    the demo world's detectors detect bit for bit as before (`benchmarks/studies/
    fused_kernels.py`; the cow also at batches of 1, 2, 3, 255 and 256), while a small test
    network's one-frame batch differs by ~3e-7 there (oneDNN choosing another kernel)."""
    weight, bias = _folded(conv, bn)
    weight = weight.contiguous(memory_format=torch.channels_last)
    geometry = (list(conv.padding), list(conv.stride), list(conv.dilation), conv.groups)
    if residual is None:
        return _POINTWISE(x, weight, bias, *geometry, "relu", [None], "")
    return _POINTWISE.binary(x, residual, weight, bias, *geometry, "add", None, "relu", [None], "")


def conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d, x: torch.Tensor, fold: bool) -> torch.Tensor:
    """``bn(conv(x))``. With `fold`, in eval mode, one convolution with the batch norm folded
    into its weights and bias: the same affine map with one pass over the activations fewer.
    Its logits differ from the unfolded pair's by float rounding (~1e-6), so only detection
    folds (`mirror_mean_maps`); training's eval passes (hard negatives, validation) do not,
    because a near-tie their choices resolved otherwise would change the trained network."""
    if not fold or bn.training:
        return bn(conv(x))
    weight, bias = _folded(conv, bn)
    return F.conv2d(x, weight, bias, stride=conv.stride, padding=conv.padding)


def _conv_relu(layers: nn.Sequential, x: torch.Tensor, fold: bool, fuse: bool) -> torch.Tensor:
    """A conv-BN-ReLU `nn.Sequential` (the stem, the stride-2 conv) on `x`: in place after
    `conv_bn`, or in one kernel with `fuse` (`conv_bn_relu`)."""
    conv, bn, _ = layers
    return conv_bn_relu(conv, bn, x) if fuse else F.relu(conv_bn(conv, bn, x, fold), inplace=True)


class ResidualBlock(nn.Module):
    """conv3x3-BN-ReLU-conv3x3-BN plus the identity, then ReLU (He et al.), stride 1."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor, fold: bool = False, fuse: bool = False) -> torch.Tensor:
        """``fold``: batch norms folded into the convolutions in eval mode (`conv_bn`);
        ``fuse`` too: each convolution with its ReLU (and the sum) in one kernel
        (`conv_bn_relu`; the caller checks `fused`)."""
        if fuse:
            y = conv_bn_relu(self.conv1, self.bn1, x)
            return conv_bn_relu(self.conv2, self.bn2, y, residual=x)
        # in place: the same values and gradients as relu(x + y) bit for bit, with two
        # full-size tensors fewer per block (neither batch norm's backward nor the sum's
        # needs the tensor that is overwritten)
        y = F.relu(conv_bn(self.conv1, self.bn1, x, fold), inplace=True)
        y = conv_bn(self.conv2, self.bn2, y, fold)
        return F.relu(y.add_(x), inplace=True)


# The largest network a config or a detector file may ask for; larger only exhausts memory.
MAX_SIZE = 2048  # px: input height or width
MAX_DEPTH = 64  # residual blocks
MAX_CHANNELS = 512  # channels per block

OUTPUTS = 7  # per cell: mask logit; log distances to the box's left, top, right, bottom
# edges (cells, from the cell's centre); the mask centroid's offset (dx, dy) from the cell (cells)


class ExtentHead(nn.Module):
    """A per-cell MLP (1x1 convs C -> C -> 7) on the trunk's features.

    Per cell: the logit that it shows the object, and, as seen from there, where the object's
    box edges and mask centroid are (FCOS-style regression). The box is read from the cells
    the detector is sure of, so a part of the object that the mask misses (clothes that match
    the wall) still lies inside the box that the rest of it predicts.

    Runs on `model.SpatialEncoder.features` (receptive field 19x19 cells at the default
    depth), so the location map and the extent share one pass of the network, and the extent
    costs two 1x1 convolutions more.
    """

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.channels = channels
        self.hidden = nn.Conv2d(channels, channels, 1)
        self.out = nn.Conv2d(channels, OUTPUTS, 1)
        # the readout's hysteresis level, calibrated after fitting (lfd_nemo.extent)
        self.register_buffer("weak_level", torch.tensor(0.5))
        # the object's typical (rows, cols) in the training video; 0: unknown
        self.register_buffer("box_cells", torch.zeros(2))

    def forward(self, features: torch.Tensor, fuse: bool = False) -> torch.Tensor:
        """``(B, C, h, w)`` features -> ``(B, 7, h, w)`` float32 (see `OUTPUTS`); ``fuse``:
        the hidden layer's ReLU in its convolution's kernel where `fused` allows."""
        if fuse and not self.training and fused(features):
            conv = self.hidden
            weight = conv.weight.contiguous(memory_format=torch.channels_last)
            hidden = _POINTWISE(
                features, weight, conv.bias, [0, 0], [1, 1], [1, 1], 1, "relu", [None], ""
            )
            return self.out(hidden).float()
        return self.out(F.relu(self.hidden(features))).float()

    def cells(self, features: torch.Tensor) -> torch.Tensor:
        """``(K, C)`` feature vectors of single cells -> ``(K, 7)`` (what is fitted)."""
        w1, w2 = self.hidden.weight[:, :, 0, 0], self.out.weight[:, :, 0, 0]
        return F.relu(features @ w1.T + self.hidden.bias) @ w2.T + self.out.bias


def unmirror(out: torch.Tensor, flip_x: bool, flip_y: bool) -> torch.Tensor:
    """Head outputs ``(B, 7, h, w)`` of a mirrored frame, as the unmirrored frame's.

    The maps flip back, and mirroring swaps left with right (top with bottom) and negates the
    centroid's offset along that axis.
    """
    # a product with +-1, not an in-place negation, so that the ONNX exporter can trace it
    if flip_x:
        sign = torch.tensor([1.0, 1, 1, 1, 1, -1, 1], dtype=out.dtype, device=out.device)
        out = out.flip(-1)[:, [0, 3, 2, 1, 4, 5, 6]] * sign.view(1, OUTPUTS, 1, 1)
    if flip_y:
        sign = torch.tensor([1.0, 1, 1, 1, 1, 1, -1], dtype=out.dtype, device=out.device)
        out = out.flip(-2)[:, [0, 1, 4, 3, 2, 5, 6]] * sign.view(1, OUTPUTS, 1, 1)
    return out


def mirror_mean_maps(
    model: nn.Module,
    x: torch.Tensor,
    views: tuple[tuple[int, ...], ...],
    extent: bool,
    channels_last: bool = False,
    fuse: bool = False,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Location logits ``(N, h, w)`` and extent maps ``(N, 7, h, w)`` (None unless `extent`)
    of network inputs ``x`` ``(N, 3, h, w)``: the means over the mirror `views` (dims to
    flip; ``()`` the frame itself), each view's maps mirrored back (a mirror is its own
    inverse), with the batch norms folded (`conv_bn`) and, with `fuse`, the convolutions
    fused with their ReLUs where `fused` allows (`conv_bn_relu`).
    `lfd_nemo.detector.Detector` (fusing) and the ONNX graph (`lfd_nemo.export`, not fusing:
    the fused kernels are oneDNN's, not ONNX operators) share it."""
    lsum = esum = None
    for dims in views:
        view = x.flip(dims) if dims else x
        if dims and channels_last:
            view = view.contiguous(memory_format=torch.channels_last)
        f = model.features(view, fold=True, fuse=fuse)  # (N, C, h, w)
        lg = model.head(f)[:, 0].float()  # (N, h, w)
        lg = lg.flip([d - 1 for d in dims]) if dims else lg
        lsum = lg if lsum is None else lsum + lg
        if extent:
            e = unmirror(model.extent(f, fuse), 3 in dims, 2 in dims)  # (N, 7, h, w)
            esum = e if esum is None else esum + e
    k = len(views)
    if k == 1:  # one view: its maps, without a pass over them that divides by 1
        return lsum, esum
    return lsum / k, (None if esum is None else esum / k)


class SpatialEncoder(nn.Module):
    """Residual conv stack, one output channel, a logit map of the input's size.

    Args:
        depth: Number of residual blocks (paper: 8).
        channels: Channels of every block (paper: 32).
        extent: Give it an `ExtentHead` (``self.extent``) from the start, to train with it;
            a head fitted after training is attached to ``extent`` instead.
        half_blocks: How many of the blocks (the last ones) run at half the input's size.
            0: none, no striding or pooling (the paper's network). Else a 3x3 stride-2 conv
            leads into them, and their features, upsampled (bilinear), are added to the
            full-size features before them: less work per frame, for an input enlarged for
            a thin object (`lfd_nemo.sizing`). The stride-2 grid is anchored at the top-left
            cell, so such a network is not exactly mirror-equivariant (mirrored training
            frames and tta's views see it shifted by a cell).
    """

    def __init__(
        self, depth: int = 4, channels: int = 16, extent: bool = False, half_blocks: int = 0
    ) -> None:
        super().__init__()
        if not 0 <= half_blocks <= depth:
            raise ValueError(f"half_blocks must be from 0 to depth ({depth}), got {half_blocks}")
        keep_freed_memory()  # its activations outgrow malloc's mmap threshold (lfd_nemo.malloc)
        self.depth = depth
        self.channels = channels
        self.half_blocks = half_blocks
        self.stem = nn.Sequential(
            nn.Conv2d(3, channels, 3, padding=1, bias=False),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
        )
        self.down = (
            nn.Sequential(
                nn.Conv2d(channels, channels, 3, stride=2, padding=1, bias=False),
                nn.BatchNorm2d(channels),
                nn.ReLU(inplace=True),
            )
            if half_blocks
            else None
        )
        self.blocks = nn.Sequential(*[ResidualBlock(channels) for _ in range(depth)])
        self.head = nn.Conv2d(channels, 1, 1)
        self.extent: ExtentHead | None = ExtentHead(channels) if extent else None
        # Images are uint8; centre and scale them here so callers never normalise.
        self.register_buffer("mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1) * 255)
        self.register_buffer("std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1) * 255)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Logit maps of a batch of images.

        Args:
            images: ``(B, 3, H, W)`` uint8 (or float in ``[0, 255]``) RGB.

        Returns:
            ``(B, H, W)`` float32 pre-softmax logits ``O``.
        """
        return self.head(self.features(images))[:, 0].float()  # (B, H, W)

    def features(
        self, images: torch.Tensor, fold: bool = False, fuse: bool = False
    ) -> torch.Tensor:
        """``(B, 3, H, W)`` uint8 RGB -> ``(B, C, H, W)`` features of the last block.

        ``fold``: in eval mode, with the batch norms folded into the convolutions (`conv_bn`:
        faster, equal up to float rounding); what detection uses. ``fuse`` too: where
        `fused` allows, each convolution runs with its ReLU (and residual sum) in one kernel
        (`conv_bn_relu`; detection on the CPU, not the ONNX graph).
        """
        x = (images.float() - self.mean) / self.std  # (B, 3, H, W)
        fuse = fuse and fold and not self.training and fused(x)
        x = _conv_relu(self.stem, x, fold, fuse)
        full = self.depth - self.half_blocks
        for block in self.blocks[:full]:
            x = block(x, fold, fuse)
        if self.down is None:
            return x  # (B, C, H, W)
        y = _conv_relu(self.down, x, fold, fuse)  # (B, C, ceil(H/2), ceil(W/2))
        for block in self.blocks[full:]:
            y = block(y, fold, fuse)
        y = F.interpolate(y, size=x.shape[-2:], mode="bilinear", align_corners=False)
        return F.relu(y.add_(x), inplace=True)  # (B, C, H, W)


def spatial_softmax(logits: torch.Tensor) -> torch.Tensor:
    """Softmax over all cells of each map.

    Args:
        logits: ``(B, h, w)``.

    Returns:
        ``(B, h, w)`` probabilities summing to 1 per map.
    """
    b, h, w = logits.shape
    return torch.softmax(logits.reshape(b, h * w), dim=1).reshape(b, h, w)


def cell_centres(h: int, w: int, device: torch.device | None = None) -> tuple[torch.Tensor, ...]:
    """Normalised cell centres: ``u`` per column ``(w,)``, ``v`` per row ``(h,)``."""
    u = (2 * torch.arange(w, device=device, dtype=torch.float32) + 1) / w - 1
    v = (2 * torch.arange(h, device=device, dtype=torch.float32) + 1) / h - 1
    return u, v


def soft_argmax(probs: torch.Tensor) -> torch.Tensor:
    """Mean location of a spatial distribution (the paper's spatial soft-argmax, eq. in III-B).

    Args:
        probs: ``(B, h, w)`` probabilities.

    Returns:
        ``(B, 2)`` float32 ``z = (u, v)`` in ``[-1, 1]``.
    """
    _, h, w = probs.shape
    u, v = cell_centres(h, w, probs.device)
    zu = (probs.sum(dim=1) * u).sum(dim=1)  # marginal over columns
    zv = (probs.sum(dim=2) * v).sum(dim=1)  # marginal over rows
    return torch.stack([zu, zv], dim=1)


def local_soft_argmax(logits: torch.Tensor, radius: int = 2) -> torch.Tensor:
    """Soft-argmax restricted to a window around the strongest cell.

    With two peaks the global mean lands between them; this readout keeps to the strongest
    one and still gives sub-cell precision.

    Args:
        logits: ``(B, h, w)`` pre-softmax logits.
        radius: Half-size of the ``(2 r + 1)^2`` window in cells; 0 gives the hard argmax.

    Returns:
        ``(B, 2)`` float32 ``z = (u, v)`` in ``[-1, 1]``.
    """
    b, h, w = logits.shape
    logits = logits.float()
    flat = logits.reshape(b, -1).argmax(dim=1)
    row = flat // w  # (B,)
    col = flat - row * w  # not `flat % w`: the ONNX exporter has no remainder by a dynamic w
    rows = torch.arange(h, device=logits.device).view(1, h, 1)
    cols = torch.arange(w, device=logits.device).view(1, 1, w)
    window = ((rows - row.view(b, 1, 1)).abs() <= radius) & (
        (cols - col.view(b, 1, 1)).abs() <= radius
    )  # (B, h, w)
    masked = logits.masked_fill(~window, float("-inf"))
    return soft_argmax(spatial_softmax(masked))


def bf16_supported() -> bool:
    """Whether this CPU runs bf16 matmuls/convs natively (AVX-512 bf16 or AMX via oneDNN)."""
    try:
        mkldnn = torch.backends.mkldnn.is_available()
        return bool(mkldnn and torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(precision: str) -> str:
    """``"auto"`` -> ``"bf16"`` where the CPU supports it, else ``"fp32"``; others unchanged."""
    if precision == "auto":
        return "bf16" if bf16_supported() else "fp32"
    return precision


@contextlib.contextmanager
def autocast(precision: str) -> Iterator[None]:
    """CPU autocast to bf16 when `precision` is ``"bf16"``; a no-op for ``"fp32"``."""
    if precision == "bf16":
        with torch.autocast("cpu", dtype=torch.bfloat16):
            yield
    else:
        yield


def to_input(frames: np.ndarray | torch.Tensor, channels_last: bool = True) -> torch.Tensor:
    """``(N, H, W, 3) uint8`` frames to the network's ``(N, 3, H, W) uint8`` input.

    With `channels_last` the memory stays NHWC (no copy), the fast layout for oneDNN convs.
    """
    t = torch.as_tensor(frames) if isinstance(frames, np.ndarray) else frames
    t = t.permute(0, 3, 1, 2)  # (N, 3, H, W), NHWC strides
    return t if channels_last else t.contiguous()
