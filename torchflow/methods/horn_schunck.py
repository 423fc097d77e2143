"""Horn-Schunck optical flow in pure torch: coarse-to-fine with warping, batched, differentiable.

Horn & Schunck, "Determining Optical Flow", Artificial Intelligence 17, 1981: minimise
∫ (I_x u + I_y v + I_t)² + α² (|∇u|² + |∇v|²) by Jacobi iterations

    u = ū − I_x (I_x ū + I_y v̄ + I_t) / (α² + I_x² + I_y²)        (and v alike),

ū being the weighted neighbour average of the paper's Fig. 2 (1/6 edge, 1/12 corner neighbours). Large
motion is handled as in Brox et al. (ECCV 2004) and Sun, Roth & Black ("Secrets of Optical Flow
Estimation", CVPR 2010): an image pyramid, and at each level the brightness constancy is linearised
around the current flow by warping frame t + 1 onto frame t (`warps` times), the smoothness term acting
on the total flow. Derivatives use the 5-point stencil [1, −8, 0, 8, −1] / 12 and are averaged over
frame t and the warped frame t + 1; pixels whose warped sample falls outside frame t + 1 get no data term.

Every step is a tensor operation over whole images (the averages and derivatives are convolutions), so it
runs on the device of its inputs and gradients flow back to both images.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from torchflow.errors import UserError

__all__ = ["REC709", "horn_schunck", "to_grey", "warp"]

REC709 = (0.2126, 0.7152, 0.0722)


def to_grey(image: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) with C = 1 or 3 -> (B, 1, H, W): Rec. 709 luminance of RGB, or the single channel."""
    if image.shape[1] == 1:
        return image
    if image.shape[1] != 3:
        raise UserError(f"images must have 1 or 3 channels, got {image.shape[1]}")
    weights = torch.tensor(REC709, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    return (image * weights).sum(1, keepdim=True)


def _conv(x: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """Depthwise 2-D convolution of (B, C, H, W) with one (kh, kw) kernel, replicate padding (same size)."""
    kh, kw = kernel.shape
    padded = F.pad(x, (kw // 2, kw // 2, kh // 2, kh // 2), mode="replicate")
    weight = kernel.to(dtype=x.dtype, device=x.device).expand(x.shape[1], 1, kh, kw)
    return F.conv2d(padded, weight, groups=x.shape[1])


_AVERAGE = torch.tensor([[1 / 12, 1 / 6, 1 / 12], [1 / 6, 0.0, 1 / 6], [1 / 12, 1 / 6, 1 / 12]])
_DERIVATIVE = torch.tensor([[1.0, -8.0, 0.0, 8.0, -1.0]]) / 12


def _gaussian(sigma: float) -> torch.Tensor:
    radius = max(1, int(3 * sigma + 0.5))
    x = torch.arange(-radius, radius + 1, dtype=torch.float64)
    g = torch.exp(-0.5 * (x / sigma) ** 2)
    return (g / g.sum())[None]


def warp(image: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample (B, C, H, W) `image` at pixel (x + u, y + v) (bilinear, pixel centres at integer + 0.5).

    Returns (warped image, (B, 1, H, W) bool: the sample lies within the pixel centres of `image`).
    """
    _, _, height, width = image.shape
    y, x = torch.meshgrid(
        torch.arange(height, dtype=flow.dtype, device=flow.device),
        torch.arange(width, dtype=flow.dtype, device=flow.device),
        indexing="ij",
    )
    sx, sy = x + flow[:, 0], y + flow[:, 1]  # B×H×W sample positions in pixel-index coordinates
    grid = torch.stack(((2 * sx + 1) / width - 1, (2 * sy + 1) / height - 1), dim=-1)
    warped = F.grid_sample(image, grid, mode="bicubic", padding_mode="border", align_corners=False)
    inside = (sx >= 0) & (sx <= width - 1) & (sy >= 0) & (sy <= height - 1)
    return warped, inside[:, None]


def _resize_flow(flow: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    height, width = flow.shape[-2:]
    resized = F.interpolate(flow, size=size, mode="bilinear", align_corners=False)
    scale = torch.tensor([size[1] / width, size[0] / height], dtype=flow.dtype, device=flow.device)
    return resized * scale.view(1, 2, 1, 1)


def _pyramid(image: torch.Tensor, scale: float, min_size: int, max_levels: int) -> list[torch.Tensor]:
    levels = [image]
    while len(levels) < max_levels:
        height, width = levels[-1].shape[-2:]
        size = (round(height * scale), round(width * scale))
        if min(size) < min_size:
            break
        levels.append(
            F.interpolate(levels[-1], size=size, mode="bilinear", align_corners=False, antialias=True)
        )
    return levels[::-1]


def horn_schunck(
    image1: torch.Tensor,
    image2: torch.Tensor,
    *,
    alpha: float = 8.0,
    iterations: int = 60,
    warps: int = 3,
    scale: float = 0.5,
    min_size: int = 12,
    max_levels: int = 6,
    sigma: float = 1.0,
) -> torch.Tensor:
    """Forward flow from image1 to image2 by coarse-to-fine Horn-Schunck with warping (module docstring).

    Args:
        image1, image2: (C, H, W) or (B, C, H, W) float images, C = 1 or 3 (RGB), values in [0, 1].
        alpha: smoothness weight α, for intensities in [0, 255] (the images are scaled by 255).
        iterations: Jacobi iterations per warp.
        warps: linearisations per pyramid level.
        scale: pyramid downsampling factor in (0, 1).
        min_size: coarsest level's shorter side is at least this many pixels.
        max_levels: at most this many pyramid levels.
        sigma: Gaussian pre-smoothing of the grey images in pixels (0 for none).

    Returns:
        (2, H, W) or (B, 2, H, W) flow in pixels (channel 0 = u right, 1 = v down), dtype and device of
        image1; differentiable with respect to both images.

    Example:
        >>> image = torch.rand(3, 32, 32)
        >>> horn_schunck(image, image).abs().max() < 1e-4
        tensor(True)
    """
    if image1.shape != image2.shape or image1.dim() not in (3, 4):
        raise UserError(
            f"image1 and image2 must be (C, H, W) or (B, C, H, W) of one shape, got {tuple(image1.shape)} "
            f"and {tuple(image2.shape)}"
        )
    if not 0 < scale < 1:
        raise UserError(f"scale must be in (0, 1), got {scale!r}")
    if alpha <= 0 or iterations < 1 or warps < 1:
        raise UserError(
            f"alpha > 0, iterations >= 1 and warps >= 1 required, got {alpha}, {iterations}, {warps}"
        )
    unbatched = image1.dim() == 3
    first, second = (image1[None], image2[None]) if unbatched else (image1, image2)
    grey = [to_grey(image) * 255.0 for image in (first, second)]
    if sigma > 0:
        g = _gaussian(sigma)
        grey = [_conv(_conv(image, g), g.T) for image in grey]
    pyramids = [_pyramid(image, scale, min_size, max_levels) for image in grey]
    alpha2 = alpha * alpha
    batch = first.shape[0]
    flow = torch.zeros(batch, 2, *pyramids[0][0].shape[-2:], dtype=first.dtype, device=first.device)
    for level1, level2 in zip(*pyramids, strict=True):
        if flow.shape[-2:] != level1.shape[-2:]:
            flow = _resize_flow(flow, tuple(level1.shape[-2:]))
        dx1, dy1 = _conv(level1, _DERIVATIVE), _conv(level1, _DERIVATIVE.T)
        for _ in range(warps):
            warped, inside = warp(level2, flow)
            ix = torch.where(inside, 0.5 * (dx1 + _conv(warped, _DERIVATIVE)), 0.0)
            iy = torch.where(inside, 0.5 * (dy1 + _conv(warped, _DERIVATIVE.T)), 0.0)
            it = torch.where(inside, warped - level1, 0.0)
            gradient = torch.cat((ix, iy), 1)  # B×2×H×W
            denominator = alpha2 + ix * ix + iy * iy
            base = flow
            for _ in range(iterations):
                average = _conv(flow, _AVERAGE)
                residual = it + ((average - base) * gradient).sum(1, keepdim=True)
                flow = average - gradient * (residual / denominator)
    return flow[0] if unbatched else flow
