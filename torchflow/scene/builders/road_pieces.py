"""The pieces street layouts are made of: ribbons along a `torchflow.scene.paths.CentreLine` (road
surfaces, sidewalks and their kerbs), fans (the road in a rounded junction corner), rows of box
buildings along a line, and the seeded uniforms that draw the buildings.

A ribbon's vertices are p(s_i) + d_j n(s_i) + z_j e_z for stations s_i along the line, lateral offsets
d_j (n the unit normal to the line's left) and heights z_j; its texture coordinates are (s_i + u0, v_j)
in metres, so a road ribbon with v = d + half width maps the road texture's lanes onto the line's lanes
however it curves. Its faces are front faces along (tangent) × (direction of increasing j): up for a
surface with d increasing, towards the line's left for a kerb whose z falls with j, to its right when z
rises.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from torchflow.scene import primitives
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import FACADES, Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.paths import CentreLine

__all__ = [
    "Uniforms",
    "boxes_placed",
    "building_places",
    "building_row",
    "fan",
    "ribbon",
    "sidewalk_and_kerb",
]


class Uniforms:
    """Uniform draws in [low, high) from a generator seeded by `seed`, taken from torch in blocks of 64: a
    block of n gives the same n values, in order, as n single draws, so what they place depends only on
    the seed. `draw((low, high))` is the next one."""

    def __init__(self, seed: int):
        self.gen = torch.Generator().manual_seed(seed)
        self.block: list[float] = []

    def __call__(self, low_high) -> float:
        if not self.block:
            self.block.extend(reversed(torch.rand(64, generator=self.gen).tolist()))
        low, high = low_high
        return low + (high - low) * self.block.pop()


def building_row(draw: Callable, lay, stop: float, keep_out=()) -> list[tuple[float, float, float, float]]:
    """(start, width, depth, height) of the buildings of one side of a street, metres along its building
    line from 0 while the start is before `stop`: each width, depth and height drawn from `lay`'s
    (a `torchflow.scene.urban.StreetLayout`) ranges, then a gap; a building that would overlap an
    interval (low, high) of `keep_out` is not drawn there, and the row goes on from that interval's high
    end (its width drawn again)."""
    x, row = 0.0, []
    while x < stop:
        width = draw(lay.building_width)
        blocked = next((high for low, high in keep_out if x < high and x + width > low), None)
        if blocked is not None:
            x = blocked
            continue
        depth, height = draw(lay.building_depth), draw(lay.building_height)
        row.append((x, width, depth, height))
        x += width + draw(lay.building_gap)
    return row


def building_places(
    line: CentreLine, row, side: float, max_depth: float = math.inf
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where the buildings of `row` (`building_row`'s) stand, their fronts on `line`: building k's front
    spans `line`'s arc length [start, start + width], it reaches `depth` (at most `max_depth`) away from
    the line on the `side` (+1 left, -1 right), turned to the line's heading at its front's middle and
    stepped back from the line by the sagitta of its width where the line bends towards it (so that no
    corner stands in front of the line).

    Returns:
        (N, 3) box centres (on z = height / 2), (N,) headings in radians and (N, 3) sizes (width along
        the heading, depth, height), float64; for `boxes_placed`.
    """
    start, width, depth, height = torch.tensor(row, dtype=torch.float64).view(-1, 4).unbind(1)
    depth = depth.clamp(max=max_depth)
    middle = start + width / 2
    bend = torch.stack([line.curvature(s) for s in (start, middle, start + width)]).mul(side).amax(0)
    bend = bend.clamp(min=0)
    radius = 1 / torch.where(bend > 0, bend, 1.0)
    sagitta = torch.where(bend > 0, radius - torch.sqrt((radius**2 - width**2 / 4).clamp(min=0)), 0.0)
    front = line.point(middle, side * sagitta)  # N×2
    _, _, heading = line.at(middle)
    normal = torch.stack((-torch.sin(heading), torch.cos(heading)), 1) * side
    centre = torch.cat((front + normal * (depth / 2)[:, None], (height / 2)[:, None]), 1)
    return centre, heading, torch.stack((width, depth, height), 1)


def boxes_placed(centre: torch.Tensor, heading: torch.Tensor, sizes: torch.Tensor) -> Mesh:
    """N closed boxes (solids) turned about z by `heading` (radians) about their `centre`s, box k's
    facade `FACADES[k % 4]`: `primitives.boxes` turned box by box."""
    n = centre.shape[0]
    facades = [FACADES[k % len(FACADES)] for k in range(n)]
    local = primitives.boxes(torch.zeros(n, 3, dtype=torch.float64), sizes, facades)
    per_box = local.verts.shape[0] // n
    cos, sin = torch.cos(heading).repeat_interleave(per_box), torch.sin(heading).repeat_interleave(per_box)
    v = local.verts
    verts = torch.stack((cos * v[:, 0] - sin * v[:, 1], sin * v[:, 0] + cos * v[:, 1], v[:, 2]), 1)
    verts = verts + centre.repeat_interleave(per_box, 0)
    return Mesh(verts, local.faces, local.uv, local.face_material, local.face_solid, local.face_class)


def ribbon(
    line: CentreLine,
    stations: torch.Tensor,
    lateral,
    height,
    v,
    material: int,
    semantic_class: int,
    u0: float = 0.0,
) -> Mesh:
    """A strip along `line` (module docstring): (N - 1) × (M - 1) quads, two triangles each (quad
    (i, j)'s are faces 2 (i (M - 1) + j) and the next).

    Args:
        line: the line it follows.
        stations: (N,) increasing arc lengths of its vertex rows.
        lateral, height, v: (M,) offset to the line's left, z and texture v of each vertex column.
        material, semantic_class: of every face.
        u0: added to the arc length for texture u.
    """
    lateral = torch.as_tensor(lateral, dtype=torch.float64)
    height = torch.as_tensor(height, dtype=torch.float64)
    v = torch.as_tensor(v, dtype=torch.float64)
    n, m = stations.numel(), lateral.numel()
    plane = line.point(stations[:, None], lateral[None, :])  # N×M×2
    verts = torch.cat((plane, height.expand(n, m)[..., None]), -1).reshape(-1, 3)
    uv = torch.stack(torch.broadcast_tensors(stations[:, None] + u0, v[None, :]), -1).reshape(-1, 2)
    idx = torch.arange(n * m).view(n, m)
    a, b = idx[:-1, :-1].reshape(-1), idx[1:, :-1].reshape(-1)
    c, d = idx[1:, 1:].reshape(-1), idx[:-1, 1:].reshape(-1)
    faces = torch.stack((torch.stack((a, b, c), 1), torch.stack((a, c, d), 1)), 1).view(-1, 3)
    face_class = torch.full((faces.shape[0],), int(semantic_class), dtype=torch.int64)
    return Mesh(verts, faces, uv, material, None, face_class)


def fan(apex, rim: torch.Tensor, material: int, semantic_class: int) -> Mesh:
    """Triangles (apex, rim[k + 1], rim[k]) on z = 0, facing up for a rim running clockwise about the apex
    seen from above; uv = (x, y) in metres.

    Args:
        apex: (2,) the shared corner.
        rim: (K, 2) the other corners, in order.
    """
    points = torch.cat((torch.as_tensor(apex, dtype=torch.float64)[None], rim.to(torch.float64)))
    verts = torch.cat((points, torch.zeros(points.shape[0], 1, dtype=torch.float64)), 1)
    k = torch.arange(1, rim.shape[0])
    faces = torch.stack((torch.zeros_like(k), k + 1, k), 1)
    face_class = torch.full((faces.shape[0],), int(semantic_class), dtype=torch.int64)
    return Mesh(verts, faces, points.clone(), material, None, face_class)


def sidewalk_and_kerb(line: CentreLine, start: float, stop: float, side: float, lay) -> list[Mesh]:
    """A sidewalk (on top of the kerb, SIDEWALK) and its kerb (facing the road, KERB), both of class
    SIDEWALK, along `line` from arc length `start` to `stop` on `side` (+1 left) of a road of
    `lay.half_road` (`lay` a `torchflow.scene.urban.StreetLayout`: its sidewalk and kerb_height)."""
    h, sw, kh = lay.half_road, lay.sidewalk, lay.kerb_height
    stations = line.stations(start, stop)
    across = torch.tensor([h, h + sw] if side > 0 else [-(h + sw), -h], dtype=torch.float64)
    top = ribbon(line, stations, across, kh, across - across[0], Material.SIDEWALK, SemanticClass.SIDEWALK)
    heights = (0.0, kh) if side > 0 else (kh, 0.0)  # rising to the right: the left kerb faces right
    kerb = ribbon(line, stations, [side * h] * 2, heights, heights, Material.KERB, SemanticClass.SIDEWALK)
    return [top, kerb]
