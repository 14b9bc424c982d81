"""The visual part of the network: single-image classification (paper Section 4.1, Table 2).

Conv1 7×7×64 → Conv2 5×5×128 → Conv3 3×3×256, each followed by ReLU, local response
normalisation across channels and 2×2 max pooling with stride 1; then ReLU1 (256) and ReLU2
(256) with dropout 0.5, and the softmax layer over the C classes.

Table 2 gives the map sizes 64×30×30, 128×13×13 and 256×11×11 for 64×64 inputs. Those sizes
follow from strides 2, 2, 1, padding 1 on Conv1 only, and pooling that keeps the map size
(2×2 windows, stride 1, the last row and column padded by repetition). Unpadded stride-1
pooling would shrink each map by one (30→29 …) and ReLU1 would not see the table's 30976
inputs; see docs/paper-mapping.md.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from daor.common.errors import InputError

FEATURE_DIM = 256


def _window_sum(x: torch.Tensor, before: int, after: int) -> torch.Tensor:
    """Σ of x over the channels c-before … c+after (zeros beyond the edges), in that order."""
    c = x.shape[1]
    if before + after == 0:
        return x.clone()
    padded = F.pad(x, (0, 0, 0, 0, before, after))
    total = padded[:, 0:c] + padded[:, 1 : 1 + c]
    for i in range(2, before + after + 1):
        total.add_(padded[:, i : i + c])
    return total


class _ChannelWindowMean(torch.autograd.Function):
    """The mean over a window of channels that `nn.LocalResponseNorm` takes with avg_pool3d.

    Bit for bit the same values and gradients (the same sums in the same order, divided by
    the window size), in a few elementwise adds instead of a slow 3-D pooling kernel.
    """

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, size: int) -> torch.Tensor:
        ctx.size = size
        return _window_sum(x, size // 2, (size - 1) // 2) / size

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor, None]:
        size = ctx.size
        return _window_sum(grad / size, (size - 1) // 2, size // 2), None


class _FusedLocalResponseNorm(torch.autograd.Function):
    """y = x · d^−β with d = k + α · mean of x² over the channel window, and its gradient
    by hand: g · d^−β − (2αβ / n) · x · Σ_window(g · x · d^−β / d). One power per pass where
    autograd takes two, and no graph of intermediates: about 10% faster a training step on
    CPU. The values are those of `nn.LocalResponseNorm`; the gradient equals autograd's up to
    rounding (tested), not bit for bit."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, size: int, alpha: float, beta: float,
                k: float) -> torch.Tensor:
        d = _window_sum(x.mul(x), size // 2, (size - 1) // 2).div_(size).mul_(alpha).add_(k)
        p = d.pow(-beta)
        ctx.save_for_backward(x, d, p)
        ctx.constants = (size, alpha * beta * 2.0 / size)
        return x * p

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        x, d, p = ctx.saved_tensors
        size, scale = ctx.constants
        gp = grad * p
        window = _window_sum(gp.mul(x).div_(d), (size - 1) // 2, size // 2)
        return gp.sub_(window.mul_(x).mul_(scale)), None, None, None, None


class LocalResponseNorm(nn.LocalResponseNorm):
    """`nn.LocalResponseNorm` with the same numerics, about twice as fast on CPU.

    With `fused_backward` (a switch, not a weight), the gradient is computed by hand in one
    pass (`_FusedLocalResponseNorm`): faster again, equal up to rounding. The two-phase
    recipe's trunk phase turns it on; Algorithm 1 keeps the exact autograd gradient, so the
    paper preset's weights stay what they are bit for bit.
    """

    fused_backward = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4:
            return super().forward(x)
        if self.fused_backward and x.requires_grad:
            return _FusedLocalResponseNorm.apply(x, self.size, self.alpha, self.beta, self.k)
        div = _ChannelWindowMean.apply(x.mul(x), self.size)
        return x / div.mul_(self.alpha).add_(self.k).pow(self.beta)


class SameSizeMaxPool(nn.Module):
    """2×2 max pooling with stride 1 that keeps the map size (pads the far edges)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.max_pool2d(F.pad(x, (0, 1, 0, 1), mode="replicate"), kernel_size=2, stride=1)


def _conv_block(c_in: int, c_out: int, kernel: int, stride: int, padding: int) -> nn.Sequential:
    """Convolution, ReLU, normalisation across channels (AlexNet's constants), pooling."""
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=padding),
        nn.ReLU(inplace=True),
        LocalResponseNorm(size=5, alpha=1e-4, beta=0.75, k=2.0),
        SameSizeMaxPool(),
    )


def conv_output_size(image_size: int) -> int:
    """Side of Conv3's maps for a square input of side `image_size` (11 for 64)."""
    s = (image_size + 2 * 1 - 7) // 2 + 1  # Conv1
    s = (s - 5) // 2 + 1  # Conv2
    return s - 3 + 1  # Conv3


#: The smallest image side the three convolutions leave a map of at least 1×1 from.
MIN_IMAGE_SIZE = next(s for s in range(1, 64) if conv_output_size(s) >= 1)


def preprocess(images: torch.Tensor) -> torch.Tensor:
    """uint8 images (B, H, W, 3) → float (B, 3, H, W) centred on zero, in [-0.5, 0.5]."""
    return images.permute(0, 3, 1, 2).float().div_(255.0).sub_(0.5)


class VisualTrunk(nn.Module):
    """Image → (ReLU2 features (B, 256), class logits (B, C)); softmax of the logits is B_t."""

    def __init__(self, num_classes: int, image_size: int = 64, dropout: float = 0.5) -> None:
        super().__init__()
        side = conv_output_size(image_size)
        if side < 1:
            raise InputError(f"images of side {image_size} are too small for the network "
                             f"(it needs at least {MIN_IMAGE_SIZE})")
        self.conv = nn.Sequential(
            _conv_block(3, 64, 7, stride=2, padding=1),  # Conv1: 64×30×30
            _conv_block(64, 128, 5, stride=2, padding=0),  # Conv2: 128×13×13
            _conv_block(128, 256, 3, stride=1, padding=0),  # Conv3: 256×11×11
        )
        self.relu1 = nn.Linear(256 * side * side, FEATURE_DIM)
        self.relu2 = nn.Linear(FEATURE_DIM, FEATURE_DIM)
        self.softmax = nn.Linear(FEATURE_DIM, num_classes)  # the layer the paper calls LU1
        self.dropout = nn.Dropout(dropout)

    def fuse_backward(self, on: bool = True) -> None:
        """Switch the normalisation layers' hand-written gradient (`LocalResponseNorm`)."""
        for module in self.modules():
            if isinstance(module, LocalResponseNorm):
                module.fused_backward = on

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.conv(x).flatten(1)
        h = self.dropout(F.relu(self.relu1(h)))
        features = self.dropout(F.relu(self.relu2(h)))
        return features, self.softmax(features)
