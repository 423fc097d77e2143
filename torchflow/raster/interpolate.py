"""Perspective-correct interpolation of per-vertex attributes over Fragments."""

from __future__ import annotations

import torch

from torchflow.errors import UserError
from torchflow.raster.fragments import Fragments

__all__ = ["interpolate"]


def interpolate(attr: torch.Tensor, fragments: Fragments, faces: torch.Tensor) -> torch.Tensor:
    """Interpolate per-vertex attributes at every pixel with the visible face's barycentrics.

    `fragments.bary` are already perspective-correct (barycentrics of the 3D hit point), so this is a
    plain weighted sum of the three vertex attributes.

    Args:
        attr: (V, C) attributes shared by the batch, or (B, V, C) per batch element; any float dtype.
        fragments: the output of `rasterize` for the same `faces`.
        faces: (F, 3) int64, as passed to `rasterize`.

    Returns:
        (B, H, W, C) in the dtype of `attr`, zeros where no surface. Differentiable in `attr` and, through
        `fragments.bary`, in the vertices.

    Example:
        >>> uv = torch.rand(num_verts, 2)
        >>> uv_image = interpolate(uv, fragments, faces)  # (B, H, W, 2)
    """
    if not isinstance(attr, torch.Tensor) or attr.dim() not in (2, 3):
        raise UserError(f"attr must have shape (V, C) or (B, V, C), got {getattr(attr, 'shape', attr)!r}")
    if not attr.is_floating_point():
        raise UserError(f"attr must be a floating-point tensor, got {attr.dtype}")
    if (
        not isinstance(faces, torch.Tensor)
        or faces.dtype != torch.int64
        or faces.dim() != 2
        or faces.shape[1] != 3
    ):
        raise UserError("faces must be an int64 tensor of shape (F, 3)")
    batch, height, width = fragments.face_id.shape
    if attr.dim() == 3 and attr.shape[0] != batch:
        raise UserError(f"attr has batch size {attr.shape[0]}, fragments have {batch}")
    num_verts, channels = attr.shape[-2], attr.shape[-1]
    low, high = (int(faces.min()), int(faces.max())) if faces.numel() else (0, -1)
    if low < 0 or high >= num_verts:
        raise UserError(f"faces must index vertices 0..{num_verts - 1} of attr, found {low}..{high}")

    flat_face = fragments.face_id.reshape(-1)
    pix = (flat_face >= 0).nonzero().view(-1)
    face = flat_face.index_select(0, pix)
    planar_bary = fragments.bary.permute(3, 0, 1, 2)  # 3×B×H×W: the rasteriser's own storage order
    flat_attr = attr.reshape(-1, channels)
    offset = (pix // (height * width)) * num_verts if attr.dim() == 3 else None
    value = None
    for k in range(3):
        vid = faces[:, k].contiguous().index_select(0, face)
        if offset is not None:
            vid = vid + offset
        weight = planar_bary[k].reshape(-1).index_select(0, pix).to(attr.dtype)
        term = flat_attr.index_select(0, vid) * weight[:, None]
        value = term if value is None else value + term
    out = torch.zeros((batch * height * width, channels), dtype=attr.dtype, device=attr.device)
    return out.index_put((pix,), value).view(batch, height, width, channels)
