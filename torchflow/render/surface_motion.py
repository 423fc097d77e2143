"""How far the surface points seen at pixels move with their faces' vertices between two views.

A point seen at a pixel lies on face f at the perspective-correct barycentrics (b0, b1, b2) of the
Fragments. On a deforming object it is, at any other instant, the same barycentrics on the same face's
vertices there, so its displacement from one camera-space view to another is Σ_i b_i · (V'_i − V_i),
with V_i, V'_i the face's vertices in the two views (`FrameView.verts`, camera-relative). The difference
is taken in float64, so a vertex that does not move gives exactly zero. The ground truth
(`torchflow.truth.flow`) and the motion blur's sample count (`torchflow.render.motion_blur`) read it.
"""

from __future__ import annotations

import torch

from torchflow.raster.fragments import Fragments

__all__ = ["vertex_displacement"]


def vertex_displacement(
    fragments: Fragments, pixels: torch.Tensor, verts_src: torch.Tensor, verts_dst: torch.Tensor, faces
) -> torch.Tensor:
    """(P, 3) float64 displacement Σ_i b_i (V'_i − V_i) of the points seen at P pixels (module docstring).

    Args:
        fragments: the source view's Fragments (B = 1).
        pixels: (P,) int64 flat indices of pixels that see a surface.
        verts_src, verts_dst: (V, 3) camera-space vertices of the source and destination views.
        faces: (F, 3) int64, the faces of both.
    """
    face = fragments.face_id[0].reshape(-1).index_select(0, pixels)
    bary = fragments.bary[0].reshape(-1, 3).index_select(0, pixels).to(torch.float64)
    corners = faces.to(face.device).index_select(0, face)  # P×3 vertex ids
    shift = torch.zeros(pixels.numel(), 3, dtype=torch.float64, device=face.device)
    for i in range(3):
        index = corners[:, i]
        before = verts_src.index_select(0, index).to(torch.float64)
        after = verts_dst.index_select(0, index).to(torch.float64)
        shift = shift + (after - before) * bary[:, i : i + 1]
    return shift
