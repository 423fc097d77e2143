"""The anti-aliasing filter of image formation: a separable Gaussian low-pass (also augmentation's).

"Filter" here is the band-limiting of an image, like a camera's optical low-pass; "blur" in torchflow
means only the shutter's motion blur (`torchflow.render.motion_blur`)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from torchflow.errors import UserError

__all__ = ["gaussian_filter"]


def gaussian_filter(image: torch.Tensor, sigma: float, border: str = "reflect") -> torch.Tensor:
    """Gaussian low-pass of a (C, H, W) image with standard deviation `sigma` pixels, radius ceil(3 sigma).

    Separable; the taps are summed as shifted slices (one multiply-add per tap), several times faster on
    CPU than a depthwise conv2d at these sizes. `border` is "reflect" (the image formation's filter) or
    "replicate" (augmentation's, which also works on images smaller than the kernel); sigma = 0 returns
    the image.
    """
    if sigma < 0 or not math.isfinite(sigma):
        raise UserError(f"sigma must be a finite number >= 0, got {sigma!r}")
    if border not in ("reflect", "replicate"):
        raise UserError(f"border must be 'reflect' or 'replicate', got {border!r}")
    if sigma == 0:
        return image
    radius = max(1, math.ceil(3 * sigma))
    taps = torch.exp(-0.5 * (torch.arange(-radius, radius + 1, dtype=torch.float64) / sigma) ** 2)
    taps = (taps / taps.sum()).tolist()
    height, width = image.shape[-2:]
    padded = F.pad(image[None], (radius, radius, radius, radius), mode=border)[0]
    rows = padded[:, :, :width] * taps[0]  # along x
    for k, weight in enumerate(taps[1:], start=1):
        rows.add_(padded[:, :, k : k + width], alpha=weight)
    out = rows[:, :height] * taps[0]  # then along y
    for k, weight in enumerate(taps[1:], start=1):
        out.add_(rows[:, k : k + height], alpha=weight)
    return out
