"""Validation of a flow field by back-warping (the paper's Section 4, Table 2).

Frame t + 1 is warped back onto frame t with the flow: warped(p) = image2(p + flow(p)), sampled
bilinearly with kornia's `remap`. Where the flow is right and brightness is constant, warped equals
image1; the normalised RMS error measures how far it is.
"""

from __future__ import annotations

import torch
from kornia.geometry.transform import remap

from torchflow.errors import UserError

__all__ = ["backward_warp", "nrmse"]


def backward_warp(image2: torch.Tensor, flow: torch.Tensor, valid: torch.Tensor | None = None):
    """Warp frame t + 1 onto frame t with forward flow.

    torchflow's pixel centres are at integer + 0.5 while kornia's unnormalised coordinates index pixel
    centres at integers, so the sampling position of pixel (i, j) is (i + u, j + v) in kornia's
    coordinates, with `align_corners=True` (its normalisation that maps index 0 and W - 1 to -1 and 1).
    kornia's default alignment would shift an identity warp by a fraction of a pixel (kornia #4504);
    with this choice a zero flow reproduces the image exactly.

    Args:
        image2: (C, H, W) or (B, C, H, W) frame t + 1.
        flow: (2, H, W) or (B, 2, H, W) forward flow from t to t + 1, pixels (u right, v down).
        valid: optional (H, W) or (B, H, W) bool, pixels whose flow is to be used.

    Returns:
        (warped, mask): warped like image2 (zeros where the mask is False); mask (H, W) or (B, H, W)
        bool where the flow is finite (and valid) and all four bilinear neighbours lie in the image.
    """
    batched = image2.dim() == 4
    if image2.dim() not in (3, 4) or flow.dim() != image2.dim() or flow.shape[-3] != 2:
        raise UserError(
            f"image2 must be (C, H, W) or (B, C, H, W) and flow (2, H, W) or (B, 2, H, W), got "
            f"{tuple(image2.shape)} and {tuple(flow.shape)}"
        )
    if flow.shape[-2:] != image2.shape[-2:]:
        raise UserError(
            f"flow size {tuple(flow.shape[-2:])} differs from image2 size {tuple(image2.shape[-2:])}"
        )
    img = image2 if batched else image2[None]
    f = flow if batched else flow[None]
    height, width = img.shape[-2:]
    finite = torch.isfinite(f).all(1)
    if valid is not None:
        finite &= valid if batched else valid[None]
    # float64 inside: kornia normalises the coordinates and grid_sample undoes it, which in float32 moves
    # an identity warp by ~1e-6; in float64 the error rounds away when the result is cast back.
    f = torch.where(finite[:, None], f, 0.0).to(torch.float64)
    cols = torch.arange(width, dtype=torch.float64, device=img.device)
    rows = torch.arange(height, dtype=torch.float64, device=img.device)
    map_x = cols[None, None, :] + f[:, 0]
    map_y = rows[None, :, None] + f[:, 1]
    warped = remap(
        img.to(torch.float64), map_x, map_y, mode="bilinear", padding_mode="zeros", align_corners=True
    )
    warped = warped.to(img.dtype)
    inside = (map_x >= 0) & (map_x <= width - 1) & (map_y >= 0) & (map_y <= height - 1)
    mask = finite & inside
    warped = warped * mask[:, None]
    return (warped, mask) if batched else (warped[0], mask[0])


def nrmse(image1: torch.Tensor, warped: torch.Tensor, mask: torch.Tensor) -> float:
    """Normalised RMS error over the mask: sqrt(mean((image1 - warped)^2)) / (max(image1) - min(image1)).

    The mean runs over all channels of the masked pixels; max and min are those of image1 over the same
    pixels and channels. This is the NRMSE of the paper's Table 2.

    Args:
        image1: (C, H, W) frame t; warped: (C, H, W) back-warped frame t + 1; mask: (H, W) bool.

    Returns:
        The NRMSE, a float; NaN if the mask is empty or image1 is constant over it.
    """
    if image1.shape != warped.shape or image1.shape[-2:] != mask.shape:
        raise UserError(
            f"image1 {tuple(image1.shape)}, warped {tuple(warped.shape)} and mask {tuple(mask.shape)} "
            "disagree"
        )
    a = image1[:, mask].to(torch.float64)
    b = warped[:, mask].to(torch.float64)
    if a.numel() == 0:
        return float("nan")
    spread = float(a.max() - a.min())
    if spread == 0:
        return float("nan")
    return float(torch.sqrt(((a - b) ** 2).mean())) / spread
