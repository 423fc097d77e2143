"""Street furniture and trees: procedural meshes in their own object frame (ISO 8855: x forward, y left,
z up, metres; base at z = 0), every part a closed solid with its Cityscapes class.

Poles, street lights, signs and traffic lights stand on the origin and face +x (their plate, lamp head
or lamps look along +x: place them with yaw so that +x looks at the traffic); a bench faces +x too; a
fence runs along +x from the origin. Trees and sign plates vary with `seed` (deterministic per seed).
"""

from __future__ import annotations

import math

import torch

from torchflow.arguments import check_seed
from torchflow.errors import UserError
from torchflow.scene import primitives
from torchflow.scene.builders.shapes import extrude, regular_polygon, spheroid
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh

__all__ = ["bench", "bin", "fence", "pole", "street_light", "traffic_light", "traffic_sign", "tree"]

TRUNK_RADIUS = 0.15
SIGN_SHAPES = ("triangle", "square", "diamond", "octagon", "round")
"""The plate shapes `traffic_sign` draws from, one per seed."""

# The rotation taking an extrusion along z into one along x: local (x, y, z) -> world (y, z, x).
_ALONG_X = torch.tensor(
    [[0.0, 0.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0, 0, 0, 1.0]], dtype=torch.float64
)


def _positive(**values) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise UserError(f"{name} must be a positive number of metres, got {value!r}")


def _column(radius: float, top: float, material: int, sides: int = 8) -> Mesh:
    """A vertical `sides`-gon prism of circumradius `radius` on the origin, from z = 0 to `top`."""
    return extrude(regular_polygon(sides, radius), 0.0, top, material)


def tree(height: float = 6.0, canopy_radius: float = 2.0, seed: int = 0) -> Mesh:
    """A tree: an octagonal trunk (radius 0.15 m) and a lumpy low-poly canopy, every face VEGETATION.

    The seed draws the canopy's depth (45-60 % of `height`) and a lump per canopy vertex (each moved
    horizontally to 80-100 % of its radius). The tree fits in 2·canopy_radius × 2·canopy_radius × height
    about the origin, its canopy's top at z = height. 112 triangles.

    Args:
        height: height of the tree, metres.
        canopy_radius: horizontal radius of the canopy, metres (> 0.15, the trunk's).
        seed: the draws' seed.
    """
    _positive(height=height, canopy_radius=canopy_radius)
    check_seed(seed)
    if canopy_radius <= TRUNK_RADIUS:
        raise UserError(f"canopy_radius must exceed the trunk radius {TRUNK_RADIUS} m, got {canopy_radius}")
    rings, segments = 5, 10
    gen = torch.Generator().manual_seed(seed)
    depth = height * (0.45 + 0.15 * float(torch.rand((), generator=gen, dtype=torch.float64)))
    lumps = 0.8 + 0.2 * torch.rand(rings - 1, segments, generator=gen, dtype=torch.float64)
    centre = height - depth / 2
    canopy = spheroid(
        (0.0, 0.0, centre),
        (canopy_radius, canopy_radius, depth / 2),
        rings,
        segments,
        Material.FOLIAGE,
        lumps,
    )
    trunk = _column(TRUNK_RADIUS, centre, Material.FACADE_4)
    return Mesh.concatenate([trunk, canopy]).labelled(SemanticClass.VEGETATION)


def pole(height: float = 4.0, radius: float = 0.06) -> Mesh:
    """A bare pole: an octagonal prism of circumradius `radius` from z = 0 to `height`, class POLE; its
    box is ±radius in x and y. 32 triangles."""
    _positive(height=height, radius=radius)
    return _column(radius, height, Material.KERB).labelled(SemanticClass.POLE)


def street_light(height: float = 6.0, arm_length: float = 1.5) -> Mesh:
    """A street light: a pole (radius 0.08 m), an arm along +x at its top and a lamp head at the arm's
    end, every face class POLE (Cityscapes counts a street light as a pole). Its box: x from -0.08 to
    arm_length + 0.15, y ±0.15, z from 0 to `height` (> 0.3). 56 triangles.

    Args:
        height: height of the arm's top, metres.
        arm_length: reach of the arm from the pole's axis, metres (> 0.45, the lamp head's length).
    """
    _positive(height=height, arm_length=arm_length)
    if height <= 0.3 or arm_length <= 0.45:
        raise UserError(
            f"street_light needs height > 0.3 and arm_length > 0.45 m, got {height}, {arm_length}"
        )
    column = _column(0.08, height - 0.02, Material.KERB)
    parts = primitives.boxes(
        [(arm_length / 2, 0.0, height - 0.05), (arm_length - 0.15, 0.0, height - 0.14)],
        [(arm_length, 0.08, 0.1), (0.6, 0.3, 0.12)],
        [Material.KERB, Material.GLASS],
    )
    return Mesh.concatenate([column, parts]).labelled(SemanticClass.POLE)


def _plate(shape: str, size: float, top: float) -> torch.Tensor:
    """(N, 2) corners (y, z) of a sign plate of the given shape fitting in `size` × `size`, its top at
    z = `top`."""
    corners = {
        "triangle": regular_polygon(3, 1.0, 90.0),
        "square": regular_polygon(4, 1.0, 45.0),
        "diamond": regular_polygon(4, 1.0, 0.0),
        "octagon": regular_polygon(8, 1.0, 22.5),
        "round": regular_polygon(16, 1.0, 0.0),
    }[shape]
    extent = (corners.max(0).values - corners.min(0).values).max()
    scaled = corners * (size / extent)
    return (
        scaled
        + torch.tensor([0.0, top], dtype=torch.float64)
        - torch.tensor([0.0, float(scaled[:, 1].max())], dtype=torch.float64)
    )


def traffic_sign(height: float = 2.5, size: float = 0.6, seed: int = 0) -> Mesh:
    """A traffic sign: a pole (radius 0.04 m, class POLE) up to the plate's middle and a plate 0.03 m thick
    in front of it (x from 0.03 to 0.06, class TRAFFIC_SIGN) facing +x, `size` across at most (its
    larger extent) with its top at `height`. The seed picks the plate's shape from `SIGN_SHAPES`
    (seed % 5): triangle, square, diamond, octagon or round.

    Args:
        height: height of the plate's top, metres (> size).
        size: height of the plate, metres.
        seed: picks the shape.
    """
    _positive(height=height, size=size)
    check_seed(seed)
    if height <= size:
        raise UserError(f"traffic_sign needs height > size, got {height}, {size}")
    shape = SIGN_SHAPES[seed % len(SIGN_SHAPES)]
    plate = extrude(_plate(shape, size, height), 0.03, 0.06, Material.PAINT).transformed(_ALONG_X)
    column = _column(0.04, height - size / 2, Material.KERB).labelled(SemanticClass.POLE)
    return Mesh.concatenate([column, plate.labelled(SemanticClass.TRAFFIC_SIGN)])


def traffic_light(height: float = 3.2) -> Mesh:
    """A traffic light: a pole (radius 0.06 m, class POLE) and a housing 0.3 × 0.3 × 0.9 m with its top at
    `height` (> 0.9) and three lamps on its front, facing +x (class TRAFFIC_LIGHT). Its box: x from -0.06
    to 0.37, y ±0.15, z from 0 to `height`. 80 triangles."""
    _positive(height=height)
    if height <= 0.9:
        raise UserError(f"traffic_light needs height > 0.9 m (the housing's), got {height}")
    column = _column(0.06, height - 0.45, Material.KERB).labelled(SemanticClass.POLE)
    middle = height - 0.45
    housing = primitives.boxes(
        [(0.19, 0.0, middle)] + [(0.35, 0.0, middle + dz) for dz in (0.27, 0.0, -0.27)],
        [(0.3, 0.3, 0.9)] + [(0.04, 0.18, 0.18)] * 3,
        [Material.TYRE] + [Material.GLASS] * 3,
    )
    return Mesh.concatenate([column, housing.labelled(SemanticClass.TRAFFIC_LIGHT)])


def bench(length: float = 1.8) -> Mesh:
    """A bench facing +x: a seat 0.45 m deep at 0.42-0.47 m, a backrest up to 0.9 m at its back and four
    legs, every face class STATIC (Cityscapes has no bench class). Its box: x ±0.225, y ±length / 2
    (> 0.3), z from 0 to 0.9. 72 triangles."""
    _positive(length=length)
    if length <= 0.3:
        raise UserError(f"bench needs length > 0.3 m, got {length}")
    half = length / 2
    legs = [(sx * 0.17, sy * (half - 0.1), 0.215) for sx in (1.0, -1.0) for sy in (1.0, -1.0)]
    parts = primitives.boxes(
        [(0.0, 0.0, 0.445), (-0.2, 0.0, 0.68)] + legs,
        [(0.45, length, 0.05), (0.05, length, 0.44)] + [(0.06, 0.06, 0.43)] * 4,
        [Material.FACADE_2, Material.FACADE_2] + [Material.TYRE] * 4,
    )
    return parts.labelled(SemanticClass.STATIC)


def bin(height: float = 0.9, radius: float = 0.25) -> Mesh:
    """A litter bin: an octagonal body and a lid 0.06 m deep, class STATIC (Cityscapes' nearest). Its box:
    ±radius in x and y, z from 0 to `height` (> 0.1). 64 triangles."""
    _positive(height=height, radius=radius)
    if height <= 0.1:
        raise UserError(f"bin needs height > 0.1 m, got {height}")
    body = _column(0.95 * radius, height - 0.05, Material.PAINT_2)
    lid = extrude(regular_polygon(8, radius), height - 0.06, height, Material.TYRE)
    return Mesh.concatenate([body, lid]).labelled(SemanticClass.STATIC)


def fence(length: float = 10.0, height: float = 1.1, post_spacing: float = 2.5) -> Mesh:
    """A fence along +x from the origin: square posts 0.08 m wide, evenly spaced at most `post_spacing`
    apart from x = 0 to x = length, and two rails (0.06 m high, 0.03 m thick) through them, every face
    class FENCE. Its box: x from -0.04 to length + 0.04, y ±0.04, z from 0 to `height` (> 0.1).

    Args:
        length: length of the run, metres.
        height: height of the posts, metres.
        post_spacing: the largest gap between neighbouring posts' axes, metres.
    """
    _positive(length=length, height=height, post_spacing=post_spacing)
    if height <= 0.1:
        raise UserError(f"fence needs height > 0.1 m, got {height}")
    posts = math.ceil(length / post_spacing) + 1
    x = torch.linspace(0.0, length, posts, dtype=torch.float64)
    zero = torch.zeros_like(x)
    centres = torch.cat(
        (
            torch.stack((x, zero, zero + height / 2), 1),
            torch.tensor(
                [[length / 2, 0.0, 0.35 * height], [length / 2, 0.0, 0.85 * height]], dtype=torch.float64
            ),
        )
    )
    sizes = torch.cat(
        (
            torch.tensor([[0.08, 0.08, height]], dtype=torch.float64).expand(posts, 3),
            torch.tensor([[length, 0.03, 0.06]] * 2, dtype=torch.float64),
        )
    )
    materials = [Material.KERB] * posts + [Material.PAINT] * 2
    return primitives.boxes(centres, sizes, materials).labelled(SemanticClass.FENCE)
