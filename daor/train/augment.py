"""Image augmentation that fits rotation tracks: small shifts and changes of light.

A test track differs from the training tracks in where the object sits in the image (the
grasp, the camera) and in its light, not in handedness or scale: so each image is shifted
by up to `shift` pixels (edges repeated) and its colour channels are scaled by a random gain
and offset, drawn per image (the config's `augment_shift`, `augment_gain`, `augment_offset`).
No flips: a mirrored left-arm view is a right-arm view.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from daor.run.config import TrainConfig


def augment_images(
    images: torch.Tensor,
    generator: torch.Generator,
    shift: int = 4,
    gain: float = 0.25,
    offset: float = 0.08,
) -> torch.Tensor:
    """uint8 (B, H, W, 3) → uint8 (B, H, W, 3), vectorised over the batch."""
    b, h, w, _ = images.shape
    device = images.device
    dy, dx = torch.randint(-shift, shift + 1, (2, b), generator=generator)
    rows = (torch.arange(h)[None, :] + dy[:, None]).clamp(0, h - 1).to(device)
    cols = (torch.arange(w)[None, :] + dx[:, None]).clamp(0, w - 1).to(device)
    shifted = images[torch.arange(b, device=device)[:, None, None], rows[:, :, None],
                     cols[:, None, :]]
    g = 1.0 + gain * (2.0 * torch.rand(b, 1, 1, 3, generator=generator) - 1.0)
    o = offset * (2.0 * torch.rand(b, 1, 1, 1, generator=generator) - 1.0)
    out = shifted.float() * g.to(device) + 255.0 * o.to(device)
    return out.round_().clamp_(0, 255).to(torch.uint8)


def augment_as(config: TrainConfig, images: torch.Tensor,
               generator: torch.Generator) -> torch.Tensor:
    """`images` augmented as `config` says (`augment_shift`, `augment_gain`,
    `augment_offset`): what both recipes train on."""
    return augment_images(images, generator, config.augment_shift, config.augment_gain,
                          config.augment_offset)
