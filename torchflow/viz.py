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

__all__ = ["color_wheel", "color_wheel_legend", "flow_to_color"]

_RAMPS = ((15, (1, 0, 0), (1, 1, 0)), (6, (1, 1, 0), (0, 1, 0)), (4, (0, 1, 0), (0, 1, 1)),
          (11, (0, 1, 1), (0, 0, 1)), (13, (0, 0, 1), (1, 0, 1)), (6, (1, 0, 1), (1, 0, 0)))  # fmt: skip


_WHEEL_SIZE = sum(n for n, _, _ in _RAMPS)  # 55

_TIE_MARGIN = 1 / 128
"""float32 colour levels closer than this to a rounding boundary (k + 1/2) are computed again in float64.
The float32 error stays below 1e-3 of a level: hypot and atan2 are within a few ulps, an angle error moves
a colour by at most 64 levels per wheel step, a radius error by its relative error times 255 levels."""

_RADIUS_MARGIN = 1e-6
"""float32 radii closer than this to 1, where the colour jumps from saturated to darkened, are computed
again in float64 (their relative error is below 5e-7)."""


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

    The result is that of float64 arithmetic. float32, float16 and bfloat16 flow is coloured in float32,
    and the few pixels whose float32 levels lie within `_TIE_MARGIN` of a rounding boundary (or whose
    radius lies within `_RADIUS_MARGIN` of 1) again in float64, which gives the same uint8 values at a
    fraction of the cost; other flow is coloured in float64.

    Args:
        flow: (2, H, W) or (B, 2, H, W), channel 0 = u (right), 1 = v (down), pixels; any device.
        max_flow: magnitude that maps to full saturation; default the largest finite valid magnitude
            (per image for a batch).
        valid: optional (H, W) or (B, H, W) bool; False pixels are black.

    Returns:
        (3, H, W) or (B, 3, H, W) uint8 RGB on flow's device, stored channel-last: `.permute(1, 2, 0)`
        (batched `.permute(0, 2, 3, 1)`) is a contiguous (H, W, 3) image, without a copy.

    Example:
        >>> flow_to_color(torch.tensor([1.0, 0.0]).view(2, 1, 1), max_flow=1.0)[:, 0, 0].tolist()
        [255, 0, 43]
    """
    if flow.dim() not in (3, 4) or flow.shape[-3] != 2:
        raise UserError(f"flow must have shape (2, H, W) or (B, 2, H, W), got {tuple(flow.shape)}")
    if max_flow is not None and not (math.isfinite(max_flow) and max_flow > 0):
        raise UserError(f"max_flow must be a positive finite number, got {max_flow!r}")
    batched = flow.dim() == 4
    f = flow if batched else flow[None]
    batch, _, height, width = f.shape
    ok = torch.isfinite(f[:, 0] * 0 + f[:, 1])  # u * 0 is NaN where u is NaN or infinite, else 0
    if valid is not None:
        ok &= valid if batched else valid[None]
    in_float32 = f.dtype in (torch.float32, torch.float16, torch.bfloat16)
    dtype = torch.float32 if in_float32 else torch.float64
    u = torch.where(ok, f[:, 0], 0.0).to(dtype).reshape(batch, -1)  # B×N, N = H·W
    v = torch.where(ok, f[:, 1], 0.0).to(dtype).reshape(batch, -1)
    ok = ok.reshape(batch, -1)
    colours = _colour_float32(u, v, ok, max_flow) if in_float32 else None
    if colours is None:  # float64 flow, or float32 flow whose magnitudes or max_flow float32 cannot hold
        u, v = u.double(), v.double()
        colours = torch.round(_levels(u, v, ok, _scale(torch.sqrt(u * u + v * v), max_flow)))
        colours = colours.to(torch.uint8)
    out = colours.view(batch, height, width, 3).permute(0, 3, 1, 2)
    return out if batched else out[0]


def _scale(magnitude: torch.Tensor, max_flow: float | None) -> torch.Tensor:
    """(B, 1) magnitude of full saturation for (B, N) magnitudes, zero where the flow is not valid."""
    if max_flow is None:
        return magnitude.amax(1, keepdim=True).clamp(min=1e-12)
    return torch.full_like(magnitude[:, :1], max_flow)


def _levels(u: torch.Tensor, v: torch.Tensor, ok: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """(..., 3) colour times 255, before rounding, of flow u, v (...), zero where `ok` is False, for the
    magnitude `scale` of full saturation (broadcast to u). Arithmetic of Baker et al.'s code."""
    radius = torch.sqrt(u * u + v * v) / scale
    # atan2(-v, -u) in (-pi, pi]: +0.0 for v == -0.0 keeps the index on the wheel.
    angle = torch.atan2(-v + 0.0, -u + 0.0) / math.pi
    position = (angle + 1) / 2 * (_WHEEL_SIZE - 1)
    k0 = position.floor().long().clamp_(0, _WHEEL_SIZE - 1)
    frac = (position - k0)[..., None]
    wheel = color_wheel(u.dtype, u.device)
    pairs = torch.cat((wheel, wheel.roll(-1, 0)), 1)  # colour k, colour k + 1 (wrapping round)
    pair = pairs.index_select(0, k0.flatten()).view(*k0.shape, 6)
    colour = (1 - frac) * pair[..., :3] + frac * pair[..., 3:]
    r = radius[..., None]
    colour = torch.where(r <= 1, 1 - r * (1 - colour), colour * 0.75)
    return torch.where(ok[..., None], colour, 0.0) * 255


def _colour_float32(
    u: torch.Tensor, v: torch.Tensor, ok: torch.Tensor, max_flow: float | None
) -> torch.Tensor | None:
    """(B, N, 3) uint8 colours of float32 flow u, v (B, N), zero where `ok` is False, equal to those of
    float64 arithmetic; None where the magnitudes or `max_flow` are out of float32's normal range."""
    finfo = torch.finfo(torch.float32)
    if max_flow is not None and not finfo.tiny <= max_flow <= finfo.max:
        return None
    magnitude = torch.hypot(u, v)
    if not torch.isfinite(magnitude.amax()):
        return None
    scale = _scale(magnitude, max_flow)
    radius = magnitude / scale
    angle = torch.atan2(0.0 - v, 0.0 - u)  # 0.0 - v: +0.0 for v == -0.0, as in `_levels`
    position = angle.mul_((_WHEEL_SIZE - 1) / (2 * math.pi)).add_((_WHEEL_SIZE - 1) / 2)
    k0 = position.to(torch.int32).view(-1)  # position is in [0, 54] up to rounding: truncation is the floor
    frac = position.sub_(k0.view_as(position))
    wheel = 255 * color_wheel(torch.float32, u.device)
    step = wheel.roll(-1, 0) - wheel  # to colour k + 1
    # level = offset + gain · wheel level: 255 - r (255 - level) inside the unit circle, 0.75 level outside
    inside = ok & (radius <= 1)
    offset = torch.where(inside, torch.rsub(radius, 255, alpha=255), 0.0)
    gain = torch.where(inside, radius, 0.75 * ok)
    slope = gain * frac
    colours = torch.empty(*u.shape, 3, dtype=torch.uint8, device=u.device)
    again = (radius - 1).abs_() <= _RADIUS_MARGIN
    for c in range(3):  # one channel at a time: contiguous (B, N) passes
        level = torch.addcmul(offset, gain, wheel[:, c].index_select(0, k0).view_as(gain))
        level.addcmul_(slope, step[:, c].index_select(0, k0).view_as(gain))
        # level + 1/2 + margin > 0, so conversion (truncation) rounds to nearest where not near a tie
        level += 0.5 + _TIE_MARGIN
        colours[..., c] = level
        again |= torch.frac(level) < 2 * _TIE_MARGIN
    b, i = again.nonzero(as_tuple=True)
    if len(b):
        scale64 = _exact_scale(u, v, magnitude, scale, max_flow)[b]
        u64, v64 = u[b, i].double(), v[b, i].double()
        colours[b, i] = torch.round(_levels(u64, v64, ok[b, i], scale64)).to(torch.uint8)
    return colours


def _exact_scale(
    u: torch.Tensor, v: torch.Tensor, magnitude: torch.Tensor, scale: torch.Tensor, max_flow: float | None
) -> torch.Tensor:
    """(B,) float64 `_scale` of float32 flow u, v (B, N), from its float32 `magnitude` and `scale`: the
    float64 magnitudes of the pixels within float32 error of the largest."""
    if max_flow is not None:
        return torch.full_like(scale[:, 0], max_flow, dtype=torch.float64)
    b, i = (magnitude >= scale * (1 - 1e-6)).nonzero(as_tuple=True)
    u64, v64 = u[b, i].double(), v[b, i].double()
    largest = torch.zeros(len(scale), dtype=torch.float64, device=u.device)
    return largest.scatter_reduce_(0, b, torch.sqrt(u64 * u64 + v64 * v64), "amax").clamp_(min=1e-12)


def color_wheel_legend(size: int = 151) -> torch.Tensor:
    """(3, size, size) uint8 image of the wheel: the colour of flow (x, y) relative to the centre."""
    c = torch.arange(size, dtype=torch.float64) - (size - 1) / 2
    v, u = torch.meshgrid(c, c, indexing="ij")
    flow = torch.stack((u, v))
    inside = (u * u + v * v) <= ((size - 1) / 2) ** 2
    return flow_to_color(flow, max_flow=(size - 1) / 2, valid=inside)
