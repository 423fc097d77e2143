"""Which pixels adaptive supersampling refines: those whose footprint may hold a visible change of surface.

A face belongs to a *surface*: the faces of one object with one material that lie in one plane with one
texture mapping (`surface_ids`). Across a seam between two faces of one surface nothing changes in the
image (same colour function, same normal, continuous depth), so a pixel needs more than its centre's
sample only where its footprint meets another surface: a silhouette against the sky, another object,
a depth step, another material, another normal or a texture seam. `refine_mask` marks every pixel whose
3 × 3 neighbourhood in the 1× raster holds more than one surface (or the sky beside a surface): the
boundary between two neighbouring pixel centres that see different surfaces crosses the footprint of one
of the two, and both are marked.

Detail smaller than the pixel spacing that no 1× pixel centre sees (a pole thinner than a pixel between
two centres) is not found: it is missed as the 1× raster misses it.
"""

from __future__ import annotations

import torch

from torchflow.caches import IdentityCache
from torchflow.raster.fragments import Fragments

__all__ = ["alone_at", "marked", "refine_mask", "row_ranks", "surface_ids", "surface_map"]

# Planes and texture mappings are compared on this grid (metres, and metres of uv per metre): the
# object-frame geometry is float64, so the faces of one surface agree to ~1e-13 and only a value within
# that of a grid line can split a surface (which then costs a refined seam, never a missed edge).
SURFACE_QUANTUM = 2.0**-20

# per geometry, dropped with it: room for every scene a shuffled dataset visits in turn (the paper preset's 32
# sequences), or each pair rebuilds its ids (~20 ms)
_SURFACES = IdentityCache(64)


def surface_ids(geometry) -> torch.Tensor:
    """(F,) int64 surface of every face of a scene's packed meshes (`Scene.geometry`), built once per
    geometry: faces share an id when they have the same object and material, lie in the same plane and
    have the same affine uv mapping, all in the object's own frame (so an id holds in every frame), and
    move with the same rigid part of it (`SceneGeometry.face_part`: a wheel's hub and a body panel
    coplanar at rest part as the wheel turns). A non-rigid face (`SceneGeometry.face_nonrigid`) is a
    surface of its own: faces coplanar at rest need not be once deformed."""
    return _SURFACES.get([geometry], None, lambda: _surface_ids(geometry))


def _surface_ids(geometry) -> torch.Tensor:
    faces = geometry.faces
    if faces.numel() == 0:
        return torch.zeros(0, dtype=torch.int64)
    p0, p1, p2 = (geometry.verts.index_select(0, faces[:, k]) for k in range(3))
    normal = torch.linalg.cross(p1 - p0, p2 - p0)
    normal = normal / normal.norm(dim=1, keepdim=True).clamp(min=1e-300)
    # One orientation per plane: the first component that is not ~0 is positive.
    second = torch.where(normal[:, 1].abs() > 1e-9, normal[:, 1], normal[:, 2])
    lead = torch.where(normal[:, 0].abs() > 1e-9, normal[:, 0], second)
    normal = normal * torch.where(lead < 0, -1.0, 1.0)[:, None]
    offset = (normal * p0).sum(1)
    # The affine uv mapping of the face's plane: uv(p) = G p + c for p in the plane.
    uv = geometry.uv
    t0, t1, t2 = (uv.index_select(0, faces[:, k]) for k in range(3))
    edges = torch.stack((p1 - p0, p2 - p0), 2)  # F × 3 × 2
    gradient = torch.stack((t1 - t0, t2 - t0), 2) @ _shared_pinv(edges)  # F × 2 × 3
    constant = t0 - (gradient @ p0[:, :, None])[:, :, 0]
    key = torch.cat(
        (
            torch.stack((geometry.face_slot, geometry.face_material), 1).to(torch.float64),
            torch.round(
                torch.cat((normal, offset[:, None], gradient.flatten(1), constant), 1) / SURFACE_QUANTUM
            ),
        ),
        1,
    )
    if geometry.face_part is not None:
        key = torch.cat((key, geometry.face_part.to(torch.float64)[:, None]), 1)
    if geometry.face_nonrigid is not None:  # each non-rigid face alone (0 for every other face)
        alone = torch.arange(1, faces.shape[0] + 1, dtype=torch.float64) * geometry.face_nonrigid
        key = torch.cat((key, alone[:, None]), 1)
    return row_ranks(key)


def _shared_pinv(edges: torch.Tensor) -> torch.Tensor:
    """(F, 2, 3) pseudo-inverses of (F, 3, 2) float64 matrices, each distinct matrix (bit for bit) inverted
    once: a street repeats its shapes (~600 distinct edge pairs among ~3,500 faces of a random scene), and
    the batched pinv inverts every matrix alone, so the values are those of one pinv over all of them."""
    shape = row_ranks(edges.flatten(1).view(torch.int64))  # by bits: -0.0 and 0.0 kept apart
    first = torch.empty(int(shape.max()) + 1, dtype=torch.int64)
    first.index_copy_(0, shape, torch.arange(edges.shape[0]))  # one face of each shape
    return torch.linalg.pinv(edges.index_select(0, first)).index_select(0, shape)


def row_ranks(key: torch.Tensor) -> torch.Tensor:
    """(N,) int64 rank of every row of an (N, C) key among its distinct rows in lexicographic order, which
    is `torch.unique(key, dim=0, return_inverse=True)[1]` bit for bit (rows compared by value, -0.0 equal
    to 0.0), formed one column at a time with 1-D uniques: ~4x faster than the unique over rows (~10 ms a
    random scene), which a random dataset pays every pair. The ranks of the rows so far, times N, plus the
    rank of the next column, order the rows by both at once, and stay below N² (no overflow)."""
    count = key.shape[0]
    ranks = torch.zeros(count, dtype=torch.int64)
    for column in key.unbind(1):
        rank = torch.unique(column, return_inverse=True)[1]
        ranks = torch.unique(ranks * count + rank, return_inverse=True)[1]
    return ranks


def surface_map(fragments: Fragments, face_surface: torch.Tensor) -> torch.Tensor:
    """(H, W) int32 surface at every pixel centre of a 1× raster (B = 1), -1 for the sky."""
    height, width = fragments.size
    table = torch.cat((face_surface.new_full((1,), -1), face_surface)).to(torch.int32)
    return table.index_select(0, (fragments.face_id[0] + 1).view(-1)).view(height, width)


def refine_mask(fragments: Fragments, face_surface: torch.Tensor) -> torch.Tensor:
    """(H, W) bool: pixels of a 1× raster (B = 1) whose 3 × 3 neighbourhood shows more than one surface.

    Args:
        fragments: the 1× Fragments of a view.
        face_surface: (F,) int64 surface per face (`surface_ids`), on the fragments' device.
    """
    return marked(surface_map(fragments, face_surface))


def marked(surface: torch.Tensor) -> torch.Tensor:
    """`refine_mask` of an (H, W) surface map (`surface_map`)."""
    height, width = surface.shape
    mask = torch.zeros(height, width, dtype=torch.bool, device=surface.device)
    # Each pair of neighbours along x, y and both diagonals that differ marks both of its pixels.
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = surface[: height - dy, max(0, -dx) : width - max(0, dx)]
        b = surface[dy:, max(0, dx) : width - max(0, -dx)]
        differ = a != b
        mask[: height - dy, max(0, -dx) : width - max(0, dx)] |= differ
        mask[dy:, max(0, dx) : width - max(0, -dx)] |= differ
    return mask


def alone_at(surface: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """(P,) bool: whether each of P pixels (flat int64 indices) of an (H, W) surface map has neither
    neighbour along x, or neither along y, on its own surface (a surface one pixel thin there, or a pixel
    at the image border beside another); reads only their four neighbours."""
    height, width = surface.shape
    flat = surface.reshape(-1)
    row = pixels // width
    col = pixels - row * width
    own = flat.index_select(0, pixels)

    def differs(step: int, inside: torch.Tensor) -> torch.Tensor:  # a neighbour outside the image differs
        return ~inside | (flat.index_select(0, torch.where(inside, pixels + step, pixels)) != own)

    alone_x = differs(-1, col > 0) & differs(1, col < width - 1)
    alone_y = differs(-width, row > 0) & differs(width, row < height - 1)
    return alone_x | alone_y
