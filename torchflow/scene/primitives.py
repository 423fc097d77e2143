"""Triangle-mesh primitives for procedural scenes: grids, boxes, subdivision and concatenation.

All builders return float64 vertices and int64 faces with front faces counter-clockwise seen from
outside (normal (v1 - v0) × (v2 - v0) pointing out), and share vertices between neighbouring faces.
Closed shapes (a box with its bottom, a prism) mark their faces as solids (`Mesh.face_solid`).
"""

from __future__ import annotations

import math

import torch

from torchflow.errors import UserError
from torchflow.scene.mesh import Mesh

__all__ = ["BOX_CORNER_SIGNS", "box", "boxes", "grid", "prism", "subdivide"]


def grid(corner, edge_u, edge_v, nu: int, nv: int, material: int = 0) -> Mesh:
    """A planar parallelogram split into nu × nv quads (2·nu·nv triangles).

    Args:
        corner: (3,) position of the grid's corner.
        edge_u, edge_v: (3,) the two edge vectors; the front face looks along edge_u × edge_v.
        nu, nv: quads along each edge (>= 1).
        material: material id of every face.

    Returns:
        A Mesh with uv in metres along the two edges.
    """
    if nu < 1 or nv < 1:
        raise UserError(f"grid needs nu, nv >= 1, got {nu}, {nv}")
    c = torch.as_tensor(corner, dtype=torch.float64)
    eu = torch.as_tensor(edge_u, dtype=torch.float64)
    ev = torch.as_tensor(edge_v, dtype=torch.float64)
    su = torch.arange(nu + 1, dtype=torch.float64) / nu
    sv = torch.arange(nv + 1, dtype=torch.float64) / nv
    verts = c + su[:, None, None] * eu + sv[None, :, None] * ev  # (nu+1)×(nv+1)×3
    uv = torch.stack(torch.broadcast_tensors(su[:, None] * eu.norm(), sv[None, :] * ev.norm()), -1)
    idx = torch.arange((nu + 1) * (nv + 1)).view(nu + 1, nv + 1)
    a, b = idx[:-1, :-1].reshape(-1), idx[1:, :-1].reshape(-1)
    c2, d = idx[1:, 1:].reshape(-1), idx[:-1, 1:].reshape(-1)
    faces = torch.cat((torch.stack((a, b, c2), 1), torch.stack((a, c2, d), 1)))
    return Mesh(verts.reshape(-1, 3), faces, uv.reshape(-1, 2), material)


def box(center, size, material: int = 0, *, bottom: bool = True) -> Mesh:
    """An axis-aligned box with outward front faces: 10 triangles without the bottom (an open surface),
    else 12 (a solid).

    Each side has its own four vertices so that its uv (metres across the side) has no seam; corners
    are computed identically for every side, so the sides meet without cracks.

    Args:
        center: (3,) centre of the box.
        size: (3,) extent along x, y, z.
        material: material id of every face.
        bottom: include the side at minimum z.
    """
    c = torch.as_tensor(center, dtype=torch.float64)[None]
    return boxes(c, torch.as_tensor(size, dtype=torch.float64)[None], [int(material)], bottom=bottom)


# Corner k of a box is centre + BOX_CORNER_SIGNS[k] · size / 2 along the box's axes; its sides as corner
# quads (counter-clockwise from outside).
BOX_CORNER_SIGNS = (
    (-1, -1, -1),
    (1, -1, -1),
    (1, 1, -1),
    (-1, 1, -1),
    (-1, -1, 1),
    (1, -1, 1),
    (1, 1, 1),
    (-1, 1, 1),
)
_BOX_SIDES = ((4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))  # +z, -y, +x, +y, -x
_BOX_BOTTOM = (0, 3, 2, 1)


def boxes(centers, sizes, materials, *, bottom: bool = True) -> Mesh:
    """N axis-aligned boxes as one mesh, equal to `Mesh.concatenate([box(c, s, m) ...])`, built at once.

    Args:
        centers: (N, 3) box centres.
        sizes: (N, 3) extents along x, y, z.
        materials: (N,) material id of each box.
        bottom: include the side at minimum z of every box.

    Returns:
        A Mesh of N · (20 or 24) vertices and N · (10 or 12) faces, box k's first; with the bottom, box k
        is solid k when its three sizes are positive (else, flat or inside out, an open surface).
    """
    c = torch.as_tensor(centers, dtype=torch.float64)
    half = torch.as_tensor(sizes, dtype=torch.float64) / 2
    material = torch.as_tensor(materials, dtype=torch.int64)
    n = c.shape[0]
    if c.dim() != 2 or c.shape[1] != 3 or half.shape != c.shape or material.shape != (n,):
        raise UserError(
            "boxes needs centers (N, 3), sizes (N, 3) and materials (N,), got "
            f"{tuple(c.shape)}, {tuple(half.shape)}, {tuple(material.shape)}"
        )
    signs = torch.tensor(BOX_CORNER_SIGNS, dtype=torch.float64)
    corners = c[:, None, :] + signs * half[:, None, :]  # N×8×3
    sides = _BOX_SIDES + ((_BOX_BOTTOM,) if bottom else ())
    quads = torch.tensor(sides, dtype=torch.int64)  # S×4
    p = corners[:, quads]  # N×S×4×3
    width = torch.linalg.vector_norm(p[:, :, 1] - p[:, :, 0], dim=-1)
    height = torch.linalg.vector_norm(p[:, :, 3] - p[:, :, 0], dim=-1)
    zero = torch.zeros_like(width)
    uv = torch.stack((zero, zero, width, zero, width, height, zero, height), -1)  # N×S×8
    k = 4 * torch.arange(len(sides))
    side_faces = torch.stack((k, k + 1, k + 2, k, k + 2, k + 3), 1).view(-1, 3)  # 2S×3
    faces = side_faces + (4 * len(sides) * torch.arange(n))[:, None, None]
    per_box = 2 * len(sides)
    # A box with a size <= 0 is flat or inside out (its faces point inward): an open surface, not a solid.
    closed = (half > 0).all(1) if bottom else torch.zeros(n, dtype=torch.bool)
    solid = torch.where(closed, torch.arange(n), -1).repeat_interleave(per_box)
    return Mesh(
        p.reshape(-1, 3), faces.reshape(-1, 3), uv.reshape(-1, 2), material.repeat_interleave(per_box), solid
    )


def prism(center, radius: float, width: float, sides: int = 8, material: int = 0) -> Mesh:
    """A closed regular prism with its axis along y (a low-poly wheel): 4·sides triangles."""
    angle = torch.arange(sides, dtype=torch.float64) * (2 * math.pi / sides)
    ring = torch.stack(
        (radius * torch.cos(angle), torch.zeros(sides, dtype=torch.float64), radius * torch.sin(angle)), 1
    )
    c = torch.as_tensor(center, dtype=torch.float64)
    left = ring + c + torch.tensor([0.0, width / 2, 0.0], dtype=torch.float64)
    right = ring + c - torch.tensor([0.0, width / 2, 0.0], dtype=torch.float64)
    verts = torch.cat((left, right, torch.stack((left.mean(0), right.mean(0)))))
    k = torch.arange(sides)
    k1 = (k + 1) % sides
    hub_l, hub_r = 2 * sides, 2 * sides + 1
    faces = torch.cat(
        (
            torch.stack((k, sides + k1, sides + k), 1),
            torch.stack((k, k1, sides + k1), 1),
            torch.stack((torch.full_like(k, hub_l), k1, k), 1),
            torch.stack((torch.full_like(k, hub_r), sides + k, sides + k1), 1),
        )
    )
    closed = radius > 0 and width > 0  # else flat or inside out: an open surface
    return Mesh(verts, faces, None, material, torch.full((faces.shape[0],), 0 if closed else -1))


def subdivide(verts: torch.Tensor, faces: torch.Tensor, n: int):
    """Split every triangle into n² congruent triangles (each edge into n segments).

    `verts` is (V, D): positions, or positions with other per-vertex attributes appended (e.g. uv as
    (V, 5)), which are interpolated the same way; vertices are welded only where every column agrees.

    New vertices on an edge are computed from the edge's two end vertices in a canonical order (by
    vertex index), so both faces sharing the edge get bit-identical points and the mesh stays
    watertight; equal points are then welded into one vertex.

    Returns:
        verts (float64), faces (F·n², 3) int64 and parent (F·n²,) int64, the source face of each new one.
    """
    if n < 1:
        raise UserError(f"subdivide needs n >= 1, got {n}")
    if n == 1:
        return verts.to(torch.float64), faces, torch.arange(faces.shape[0])
    # Lattice points (i, j) with i + j <= n: weights (n - i - j, i, j) on corners (0, 1, 2).
    ij = [(i, j) for i in range(n + 1) for j in range(n + 1 - i)]
    lattice = torch.tensor(ij, dtype=torch.int64)
    weights = torch.stack((n - lattice.sum(1), lattice[:, 0], lattice[:, 1]), 1)  # L×3
    index = {p: k for k, p in enumerate(ij)}
    small = []
    for i in range(n):
        for j in range(n - i):
            small.append((index[(i, j)], index[(i + 1, j)], index[(i, j + 1)]))
            if i + j < n - 1:
                small.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    small = torch.tensor(small, dtype=torch.int64)  # n²×3, same orientation as the parent

    v64 = verts.to(torch.float64)
    order = torch.argsort(faces, dim=1)  # canonical corner order by vertex index
    sorted_ids = torch.gather(faces, 1, order)
    sorted_w = (
        weights[:, None, :].expand(-1, faces.shape[0], -1).gather(2, order[None].expand(len(ij), -1, -1))
    )
    corners = v64[sorted_ids]  # F×3×D
    w = sorted_w.to(torch.float64)  # L×F×3
    points = (w[..., 0:1] * corners[None, :, 0] + w[..., 1:2] * corners[None, :, 1]) + w[..., 2:3] * corners[
        None, :, 2
    ]
    points = (points / n).permute(1, 0, 2).reshape(-1, v64.shape[1])  # (F·L)×D
    welded, inverse = torch.unique(points, dim=0, return_inverse=True)
    local = small[None] + (torch.arange(faces.shape[0]) * len(ij))[:, None, None]
    new_faces = inverse[local.reshape(-1, 3)]
    parent = torch.arange(faces.shape[0]).repeat_interleave(small.shape[0])
    return welded, new_faces, parent
