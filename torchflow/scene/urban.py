"""The paper's urban scenario, built procedurally: a straight two-lane road with sidewalks and kerbs, a
cross road, box buildings of varied width and height on both sides, and low-poly vehicles.

World frame: ISO 8855 vehicle axes, x forward along the road, y to the left, z up, metres; the road
surface is z = 0 and the road's centre line is y = 0. Traffic drives on the right: the ego lane is
y in [-3.5, 0], the opposite lane y in [0, 3.5].
"""

from __future__ import annotations

from dataclasses import dataclass

from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene import primitives
from torchflow.scene.builders.road_pieces import Uniforms, building_row
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import FACADES, Material
from torchflow.scene.mesh import Mesh

__all__ = ["StreetLayout", "street", "vehicle"]


@dataclass(frozen=True)
class StreetLayout:
    """Dimensions of the street, metres.

    Attributes:
        half_road: half the road width (one lane).
        sidewalk: sidewalk width.
        kerb_height: kerb height above the road.
        length: road length along x, from x = -5.
        cross_x: x of the cross road's centre line.
        cross_width: width of the cross road.
        cross_length: how far the cross road extends to each side.
        building_width: (min, max) width of a building along the road.
        building_depth: (min, max) depth of a building away from the road.
        building_height: (min, max) height.
        building_gap: (min, max) gap between neighbouring buildings.
        setback: gap between the sidewalk and the building fronts.
    """

    half_road: float = 3.5
    sidewalk: float = 3.0
    kerb_height: float = 0.15
    length: float = 200.0
    cross_x: float = 45.0
    cross_width: float = 8.0
    cross_length: float = 80.0
    building_width: tuple[float, float] = (4.5, 10.0)
    building_depth: tuple[float, float] = (8.0, 15.0)
    building_height: tuple[float, float] = (6.0, 30.0)
    building_gap: tuple[float, float] = (0.5, 2.5)
    setback: float = 0.5

    def __post_init__(self):
        for name in ("half_road", "sidewalk", "kerb_height", "length", "cross_width", "cross_length"):
            if not getattr(self, name) > 0:
                raise UserError(f"StreetLayout.{name} must be positive, got {getattr(self, name)!r}")
        if self.setback < 0:
            raise UserError(f"StreetLayout.setback must be >= 0, got {self.setback!r}")
        for name in ("building_width", "building_depth", "building_height", "building_gap"):
            low, high = getattr(self, name)
            positive = low > 0 if name != "building_gap" else low >= 0
            if not (positive and high >= low):
                raise UserError(
                    f"StreetLayout.{name} must be (min, max) with 0 < min <= max, got {(low, high)!r}"
                )


def street(layout: StreetLayout = StreetLayout(), seed: int = 0) -> Mesh:
    """The static street as one mesh with materials and classes (road, sidewalk, building; the kerbs are
    sidewalk); buildings are drawn deterministically from `seed`."""
    draw = Uniforms(seed)
    lay = layout
    cross_lo, cross_hi = lay.cross_x - lay.cross_width / 2, lay.cross_x + lay.cross_width / 2
    centres, sizes, facades = [], [], []
    first = _GROUND_PARTS  # the facade cycle continues the count of the ground parts
    for side in (1.0, -1.0):
        for x, width, depth, height in building_row(
            draw, lay, lay.length - 20, [(cross_lo - 2, cross_hi + 2)]
        ):
            y_front = side * (lay.half_road + lay.sidewalk + lay.setback)
            centres.append((x + width / 2, y_front + side * depth / 2, height / 2))
            sizes.append((width, depth, height))
            facades.append(FACADES[(first + len(facades)) % len(FACADES)])
    ground = _ground(lay)
    if not centres:
        return Mesh.concatenate([ground])
    buildings = primitives.boxes(centres, sizes, facades).labelled(SemanticClass.BUILDING)
    return Mesh.concatenate([ground, buildings])


_GROUND_PARTS = 11  # road, 2 × 2 × (sidewalk, kerb), 2 cross-road halves


@memoize(maxsize=8)
def _ground(lay: StreetLayout) -> Mesh:
    """The road, sidewalks, kerbs and cross road of a layout (the same for every building seed)."""
    x_start, x_end = -5.0, lay.length - 5.0
    cross_lo, cross_hi = lay.cross_x - lay.cross_width / 2, lay.cross_x + lay.cross_width / 2
    # Every surface faces up, and each kerb faces the road (normals (v1 - v0) × (v2 - v0) point out).
    road = 2 * lay.half_road
    parts = [
        primitives.grid(
            (x_start, -lay.half_road, 0.0), (lay.length, 0, 0), (0, road, 0), 100, 6, Material.ROAD
        ).labelled(SemanticClass.ROAD)
    ]
    for side in (1.0, -1.0):
        y_low = lay.half_road if side > 0 else -(lay.half_road + lay.sidewalk)
        for x0, x1 in ((x_start, cross_lo), (cross_hi, x_end)):
            n = max(1, round((x1 - x0) / 2))
            dx = (x1 - x0, 0, 0)
            top = primitives.grid(
                (x0, y_low, lay.kerb_height), dx, (0, lay.sidewalk, 0), n, 2, Material.SIDEWALK
            )
            if side > 0:
                kerb = primitives.grid(
                    (x0, lay.half_road, 0.0), dx, (0, 0, lay.kerb_height), n, 1, Material.KERB
                )
            else:
                kerb = primitives.grid(
                    (x0, -lay.half_road, lay.kerb_height), dx, (0, 0, -lay.kerb_height), n, 1, Material.KERB
                )
            parts += [top.labelled(SemanticClass.SIDEWALK), kerb.labelled(SemanticClass.SIDEWALK)]
        y_start = lay.half_road if side > 0 else -lay.cross_length
        cross = (0, lay.cross_length - lay.half_road, 0)
        parts.append(
            primitives.grid(
                (cross_lo, y_start, 0.0), (lay.cross_width, 0, 0), cross, 4, 38, Material.ROAD_PLAIN
            ).labelled(SemanticClass.ROAD)
        )
    return Mesh.concatenate(parts)


def vehicle(
    length: float = 4.2, width: float = 1.8, height: float = 1.5, paint: int = Material.PAINT
) -> Mesh:
    """A low-poly car in its own frame: body, cabin and four wheels; x forward, z up, origin on the ground
    below the centre of the body, every face of class VEHICLE. 118 triangles."""
    wheel_r, wheel_w = 0.33, 0.22
    if not (length > 0 and width > 2 * wheel_w and height > wheel_r):
        raise UserError(
            f"vehicle needs length > 0, width > {2 * wheel_w} and height > {wheel_r} m (room for the "
            f"wheels and a body), got {length}, {width}, {height}"
        )
    body_h = 0.55 * height - wheel_r * 0.5
    body = primitives.box((0.0, 0.0, wheel_r * 0.5 + body_h / 2), (length, width, body_h), paint)
    cabin_h = height - (wheel_r * 0.5 + body_h)
    cabin = primitives.box(
        (-0.1 * length, 0.0, height - cabin_h / 2),
        (0.55 * length, 0.9 * width, cabin_h),
        Material.GLASS,
        bottom=False,
    )
    wheels = [
        primitives.prism(
            (sx * 0.32 * length, sy * (width / 2 - wheel_w / 2 + 0.02), wheel_r),
            wheel_r,
            wheel_w,
            6,
            Material.TYRE,
        )
        for sx in (1.0, -1.0)
        for sy in (1.0, -1.0)
    ]
    # Wheels stand slightly outside the body so that no wheel face is coplanar with a body face.
    return Mesh.concatenate([body, cabin, *wheels]).labelled(SemanticClass.CAR)
