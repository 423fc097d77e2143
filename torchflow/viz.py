"""Flow colour coding of Baker et al., "A Database and Evaluation Methodology for Optical Flow" (ICCV 2007),
the Middlebury colour wheel used by the paper's figures.

Hue gives the direction, saturation the magnitude relative to `max_flow`: zero flow is white, flow of
magnitude max_flow is the fully saturated wheel colour, larger flow is the wheel colour darkened by 25 %.
The wheel has 55 colours in six ramps (red-yellow 15, yellow-green 6, green-cyan 4, cyan-blue 11,
blue-magenta 13, magenta-red 6). Invalid pixels (NaN or Inf flow, or False in `valid`) are black.
"""

from __future__ import annotations

import math

import torch

from torchflow.errors import UserError

_RAMPS = ((15, (1, 0, 0), (1, 1, 0)), (6, (1, 1, 0), (0, 1, 0)), (4, (0, 1, 0), (0, 1, 1)),
          (11, (0, 1, 1), (0, 0, 1)), (13, (0, 0, 1), (1, 0, 1)), (6, (1, 0, 1), (1, 0, 0)))  # fmt: skip


def color_wheel(dtype=torch.float32, device=None) -> torch.Tensor:
    """(55, 3) colours of the Middlebury wheel in [0, 1], with the reference code's integer steps
    (channel values floor(255 · i / n) along each ramp)."""
    rows = []
    for n, start, end in _RAMPS:
        i = torch.arange(n, dtype=torch.float64)[:, None]
        rising = torch.floor(255 * i / n)
        s, e = torch.tensor(start, dtype=torch.float64), torch.tensor(end, dtype=torch.float64)
        # a channel that rises goes 0 -> 255, one that falls 255 -> 0, others stay at their value
        rows.append(torch.where(e > s, rising, torch.where(e < s, 255 - rising, 255 * s)))
    return (torch.cat(rows) / 255).to(dtype=dtype, device=device)


def flow_to_color(
    flow: torch.Tensor, max_flow: float | None = None, valid: torch.Tensor | None = None
) -> torch.Tensor:
    """Colour-code flow with the Middlebury wheel.

    Args:
        flow: (2, H, W) or (B, 2, H, W), channel 0 = u (right), 1 = v (down), pixels; any device.
        max_flow: magnitude that maps to full saturation; default the largest finite valid magnitude
            (per image for a batch).
        valid: optional (H, W) or (B, H, W) bool; False pixels are black.

    Returns:
        (3, H, W) or (B, 3, H, W) uint8 RGB.
    """
    if flow.dim() not in (3, 4) or flow.shape[-3] != 2:
        raise UserError(f"flow must have shape (2, H, W) or (B, 2, H, W), got {tuple(flow.shape)}")
    if max_flow is not None and not (math.isfinite(max_flow) and max_flow > 0):
        raise UserError(f"max_flow must be a positive finite number, got {max_flow!r}")
    batched = flow.dim() == 4
    f = (flow if batched else flow[None]).to(torch.float64)
    ok = torch.isfinite(f).all(1)
    if valid is not None:
        ok &= valid if batched else valid[None]
    u, v = torch.where(ok, f[:, 0], 0.0), torch.where(ok, f[:, 1], 0.0)
    magnitude = torch.sqrt(u * u + v * v)
    if max_flow is None:
        scale = magnitude.masked_fill(~ok, 0).flatten(1).amax(1).clamp(min=1e-12)[:, None, None]
    else:
        scale = torch.full_like(magnitude[:, :1, :1], max_flow)
    radius = magnitude / scale
    wheel = color_wheel(torch.float64, f.device)
    n = wheel.shape[0]
    # atan2(-v, -u) in (-pi, pi]: +0.0 for v == -0.0 keeps the index on the wheel.
    angle = torch.atan2(-v + 0.0, -u + 0.0) / math.pi
    position = (angle + 1) / 2 * (n - 1)
    k0 = position.floor().long().clamp_(0, n - 1)
    k1 = (k0 + 1) % n
    frac = (position - k0)[..., None]
    colour = (1 - frac) * wheel[k0] + frac * wheel[k1]  # B×H×W×3
    r = radius[..., None]
    colour = torch.where(r <= 1, 1 - r * (1 - colour), colour * 0.75)
    colour = torch.where(ok[..., None], colour, 0.0)
    out = torch.round(colour * 255).to(torch.uint8).permute(0, 3, 1, 2).contiguous()
    return out if batched else out[0]


def color_wheel_legend(size: int = 151) -> torch.Tensor:
    """(3, size, size) uint8 image of the wheel: the colour of flow (x, y) relative to the centre."""
    c = torch.arange(size, dtype=torch.float64) - (size - 1) / 2
    v, u = torch.meshgrid(c, c, indexing="ij")
    flow = torch.stack((u, v))
    inside = (u * u + v * v) <= ((size - 1) / 2) ** 2
    return flow_to_color(flow, max_flow=(size - 1) / 2, valid=inside)
