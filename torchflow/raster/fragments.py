"""The rasteriser's output: which face is visible at each pixel centre, at what depth, and where on it."""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["Fragments"]


@dataclass(frozen=True)
class Fragments:
    """Per-pixel visibility of one batch of rasterised views.

    Every field has a leading batch dimension B, also for an unbatched call (then B = 1). Pixel (i, j) of
    an H×W image is `[b, j, i]`; its centre is at continuous coordinates (i + 0.5, j + 0.5).

    Attributes:
        face_id: (B, H, W) int64. face_id[b, j, i] = f, the index into `faces` of the face visible at the
            pixel centre; -1 where no surface covers the centre.
        object_id: (B, H, W) int64. The object id of the visible face: its entry of `rasterize`'s
            `face_object` (a `torchflow.view.FrameView` passes the scene's `SceneObject.object_id`s, so
            a view's Fragments hold object ids, never slots); 0 on every covered pixel when no
            `face_object` was given; -1 where no surface.
        depth: (B, H, W), the dtype of the vertices. Camera-space z of the visible point (not the distance
            along the ray); +inf where no surface. Differentiable in the vertices.
        bary: (B, H, W, 3), the dtype of the vertices. Perspective-correct barycentric coordinates of the
            visible point on face `face_id` (weights of its vertices 0, 1, 2, summing to 1); zeros where
            no surface. Differentiable in the vertices.
    """

    face_id: torch.Tensor
    object_id: torch.Tensor
    depth: torch.Tensor
    bary: torch.Tensor

    @property
    def covered(self) -> torch.Tensor:
        """(B, H, W) bool, True where a surface covers the pixel centre."""
        return self.face_id >= 0

    @property
    def size(self) -> tuple[int, int]:
        """(H, W), the image size."""
        return (self.face_id.shape[1], self.face_id.shape[2])
