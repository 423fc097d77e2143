"""Street layouts: the straight street of the paper, a street that curves with radius R, T and X junctions,
with zebra crosswalks; and the lane routes a vehicle or the on-board camera drives through them.

World frame as `torchflow.scene.urban`'s: x forward, y left, z up, metres, road surface z = 0; the road
starts at x = -5 heading +x with its centre line on y = 0, and traffic drives on the right (the ego lane's
centre is half_road / 2 right of the centre line). Every layout is made of the parts of `urban.street`
with its `StreetLayout`'s widths and building ranges: a road of width 2·half_road (material ROAD, class
ROAD, texture uv = (arc length along the centre line, lateral offset + half_road), so the road texture's
dashed centre line and edge lines follow the lanes through every curve), sidewalks of width `sidewalk` on
kerbs `kerb_height` high (SIDEWALK / KERB, class SIDEWALK), and box buildings (facades, class BUILDING)
drawn from `seed` whose fronts stand `setback` behind the sidewalks.

- "straight": `urban.street` itself, bit for bit (its own cross road at cross_x, ROAD_PLAIN).
- "curve": the road runs `lead_m` straight, then along an arc of centre-line radius `radius_m` through
  `angle_deg` (> 0 turns left), then straight on, `length` metres of centre line in all; sidewalks, kerbs
  and buildings follow it (their edges are concentric arcs of radius R ± half_road, R ± (half_road +
  sidewalk), ...; a building on the inner side reaches at most 60 % of the way to the arc's centre).
- "t_junction" / "x_junction": the straight road crossed at x = cross_x by a road of the same width running
  `cross_length` metres to the left (T) or to both sides (X); the kerbs turn round each corner on a
  quarter circle of radius `corner_m` (> sidewalk), the road inside a corner filled (ROAD_PLAIN) up to it.
  The X junction's square where the roads cross is ROAD_PLAIN (no markings); the T's main road runs
  through with its markings. Buildings line the main road and both sides of each arm, none on the corner
  lots.
- A junction after a curve (`bend_deg` != 0 on "t_junction" / "x_junction"): the main road runs `lead_m`
  straight, bends by `bend_deg` on an arc of centre-line radius `radius_m` (as a curve's), then runs
  straight on through the junction, whose centre is `cross_x + 5` metres of centre line from the road's
  start (on the straight road, x = cross_x); the junction, its arms, corners, crosswalks and turning
  routes are the straight road's, turned and moved with the road's heading there. Everything of the
  junction (its corners, crosswalks and the 2 m beyond them) lies on the straight after the bend.

Crosswalks (`crosswalks=True`): zebra stripes across the road, `CROSSWALK_LENGTH` = 3 m along it, stripes
`STRIPE_WIDTH` = 0.5 m wide `STRIPE_GAP` = 0.5 m apart, parallel to the traffic and centred across the
road (7 stripes on a 7 m road, the outer ones 0.25 m from the road's edges): mid-block on a curve's lead
(`crosswalk_m` metres of centre line from the road's start), and on every approach of a junction, 1 m
outside the corner's kerb arc. The stripes are faces of the road surface itself (coplanar, no offset),
material ROAD with texture uv held at a point of the texture's paint (`PAINT_UV`): they show the road
texture's marking paint, and the class map labels them LANE_MARKING, torchflow's class for paint on the
road (`torchflow.scene.classes`; Cityscapes annotates road markings, crosswalks included, as road).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch

from torchflow.arguments import check_seed
from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene.builders.road_pieces import (
    Uniforms,
    boxes_placed,
    building_places,
    building_row,
    fan,
    ribbon,
    sidewalk_and_kerb,
)
from torchflow.scene.classes import SemanticClass
from torchflow.scene.materials import Material
from torchflow.scene.mesh import Mesh
from torchflow.scene.paths import Arc, CentreLine, Line
from torchflow.scene.textures import CENTRE_LINE, DASH
from torchflow.scene.urban import StreetLayout, street

__all__ = [
    "CROSSWALK_LENGTH",
    "LAYOUTS",
    "PAINT_UV",
    "ROUTES",
    "STRIPE_GAP",
    "STRIPE_WIDTH",
    "RoadLayout",
    "centre_line",
    "crosswalk_starts",
    "lane_line",
    "road",
    "route",
]

LAYOUTS = ("straight", "curve", "t_junction", "x_junction")
ROUTES = ("straight", "left", "right")
"""Routes through a layout: "straight" follows the main road (through a curve, straight over a
junction); "left" and "right" turn into a junction's arm (a T junction's arm is on the left)."""
CROSSWALK_LENGTH = 3.0
STRIPE_WIDTH = 0.5
STRIPE_GAP = 0.5
PAINT_UV = (DASH / 2, CENTRE_LINE)
"""The road-texture uv (metres) a crosswalk stripe's vertices all take: the middle of a centre-line dash."""
_START_X = -5.0  # where every road starts, as urban.street's
_INNER_REACH = 0.6  # a building inside a curve reaches at most this share of the way to the arc's centre


@dataclass(frozen=True)
class RoadLayout:
    """Which street to build (module docstring).

    Attributes:
        kind: one of `LAYOUTS`.
        street: widths, length, cross_x, cross_length and building ranges (`urban.StreetLayout`; the
            junctions' crossing road has the main road's width, not `cross_width`).
        radius_m: a curve's centre-line radius, metres (> half_road + sidewalk + setback).
        angle_deg: how far a curve turns, degrees in [-180, 180], not 0 (> 0: left).
        lead_m: a curve's straight road before the arc, metres of centre line (> 0).
        corner_m: a junction's kerb corner radius, metres (> sidewalk).
        crosswalks: zebra crosswalks (not on "straight", which is the paper's street as it is).
        crosswalk_m: where a curve's crosswalk starts, metres of centre line from the road's start (the
            crosswalk must lie on the lead).
        bend_deg: a junction's approach: the main road bends by this many degrees (in [-90, 90]; > 0:
            left) on an arc of radius_m after lead_m, before the junction; 0: the straight road.
    """

    kind: str = "straight"
    street: StreetLayout = field(default_factory=StreetLayout)
    radius_m: float = 40.0
    angle_deg: float = 60.0
    lead_m: float = 40.0
    corner_m: float = 6.0
    crosswalks: bool = False
    crosswalk_m: float = 25.0
    bend_deg: float = 0.0

    def __post_init__(self):
        if self.kind not in LAYOUTS:
            raise UserError(f"RoadLayout.kind must be one of {LAYOUTS}, got {self.kind!r}")
        if not isinstance(self.street, StreetLayout):
            raise UserError(f"RoadLayout.street must be a StreetLayout, got {type(self.street).__name__}")
        if not isinstance(self.crosswalks, bool):
            raise UserError(f"RoadLayout.crosswalks must be a bool, got {self.crosswalks!r}")
        for name in ("radius_m", "angle_deg", "lead_m", "corner_m", "crosswalk_m", "bend_deg"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise UserError(f"RoadLayout.{name} must be a finite number, got {value!r}")
        lay = self.street
        if self.kind == "straight" and self.crosswalks:
            _refuse("crosswalks", "False on the straight layout (the paper's street as it is)", True)
        if self.kind == "curve":
            reach = lay.half_road + lay.sidewalk + lay.setback
            if not self.radius_m > reach:
                _refuse("radius_m", f"> half_road + sidewalk + setback = {reach} m", self.radius_m)
            if not (self.angle_deg != 0 and abs(self.angle_deg) <= 180):
                _refuse("angle_deg", "in [-180, 180] and not 0", self.angle_deg)
            if not 0 < self.lead_m < lay.length:
                _refuse("lead_m", f"in (0, street.length = {lay.length})", self.lead_m)
            last = self.lead_m - CROSSWALK_LENGTH
            if self.crosswalks and not 0 <= self.crosswalk_m <= last:
                _refuse("crosswalk_m", f"on the lead, in [0, {last}]", self.crosswalk_m)
        if self.kind in ("t_junction", "x_junction"):
            if not self.corner_m > lay.sidewalk:
                _refuse("corner_m", f"> the sidewalk width {lay.sidewalk} m", self.corner_m)
            reach = lay.half_road + self.corner_m + CROSSWALK_LENGTH + 2
            if not (reach - _START_X < lay.cross_x < lay.length + _START_X - reach):
                _refuse("street.cross_x", f"{reach} m of road or more each side of the junction", lay.cross_x)
            if not lay.cross_length > reach:
                _refuse("street.cross_length", f"> {reach} m", lay.cross_length)
            if self.bend_deg != 0:
                self._check_bend(reach)
        elif self.bend_deg != 0:
            _refuse("bend_deg", '0 but on "t_junction" and "x_junction" (a curve turns by angle_deg)',
                    self.bend_deg)  # fmt: skip

    def _check_bend(self, reach: float) -> None:
        lay = self.street
        if not abs(self.bend_deg) <= 90:
            _refuse("bend_deg", "in [-90, 90]", self.bend_deg)
        clear = lay.half_road + lay.sidewalk + lay.setback
        if not self.radius_m > clear:
            _refuse("radius_m", f"> half_road + sidewalk + setback = {clear} m", self.radius_m)
        bend_end = self.lead_m + Arc(self.radius_m, self.bend_deg).length
        if not (self.lead_m > 0 and bend_end + reach <= lay.cross_x - _START_X):
            _refuse(
                "street.cross_x",
                f"{reach} m or more of straight road after the bend (which ends {bend_end:.6g} m along the "
                f"centre line) before the junction, i.e. >= {bend_end + reach + _START_X:.6g}",
                lay.cross_x,
            )

    @property
    def arms(self) -> tuple[float, ...]:
        """The sides of the main road a junction's crossing road runs to: +1 left, -1 right."""
        return {"t_junction": (1.0,), "x_junction": (1.0, -1.0)}.get(self.kind, ())


def _refuse(name: str, expected: str, value) -> None:
    raise UserError(f"RoadLayout.{name} must be {expected}, got {value!r}")


def centre_line(layout: RoadLayout) -> CentreLine:
    """The main road's centre line, from (-5, 0) heading +x: `street.length` metres."""
    lay = layout.street
    angle = layout.angle_deg if layout.kind == "curve" else layout.bend_deg
    if layout.kind == "straight" or angle == 0:
        return CentreLine([Line(lay.length)], (_START_X, 0.0))
    arc = Arc(layout.radius_m, angle)
    rest = lay.length - layout.lead_m - arc.length
    pieces = [Line(layout.lead_m), arc] + ([Line(rest)] if rest > 0 else [])
    return CentreLine(pieces, (_START_X, 0.0))


def _placed(layout: RoadLayout, x: float, y: float, heading_deg: float) -> tuple[tuple[float, float], float]:
    """A point (x, y) and heading of the junction as it is on the straight road, placed on the layout's
    road: itself without a bend; after one, turned and moved with the road at the junction's centre
    (x - cross_x along the road from there, y to its left)."""
    if layout.bend_deg == 0:
        return (x, y), heading_deg
    lay = layout.street
    along = torch.tensor(lay.cross_x - _START_X + (x - lay.cross_x), dtype=torch.float64)
    px, py = centre_line(layout).point(along, y).tolist()
    _, _, theta = centre_line(layout).at(along)
    return (px, py), heading_deg + math.degrees(float(theta))


def _arm_line(layout: RoadLayout, side: float) -> CentreLine:
    """A junction arm's centre line: from the junction's centre along ±y, `cross_length` metres."""
    start, heading = _placed(layout, layout.street.cross_x, 0.0, 90.0 * side)
    return CentreLine([Line(layout.street.cross_length)], start, heading)


def lane_line(layout: RoadLayout, lateral: float) -> CentreLine:
    """The main road's line `lateral` metres left of its centre line (a lane's centre: -half_road / 2 is
    the ego lane, +half_road / 2 the oncoming one, driven in reverse)."""
    return centre_line(layout).offset(lateral)


def route(layout: RoadLayout, turn: str = "straight", lane: float | None = None) -> CentreLine:
    """The path of a vehicle in a lane on the right through the layout, from (-5, lane) heading +x.

    "straight" keeps to the main road's lane (through a curve too); at a junction "left" turns on an arc
    of radius half_road - lane (from where the crossing road begins to the far lane of the arm on the
    left, heading +y) and "right" on the arc concentric with the corner's kerb, radius corner_m +
    half_road + lane (into the near lane of the arm on the right, heading -y); each runs on to the arm's
    end.

    Args:
        layout: the street.
        turn: one of `ROUTES`.
        lane: the lane centre's lateral offset, metres (default -half_road / 2); for turns in
            (-half_road, 0).
    """
    lay = layout.street
    h = lay.half_road
    lane = -h / 2 if lane is None else float(lane)
    if turn not in ROUTES:
        raise UserError(f"turn must be one of {ROUTES}, got {turn!r}")
    if turn == "straight":
        if not -h < lane < h:
            raise UserError(f"lane must lie on the road, in ({-h}, {h}), got {lane}")
        return lane_line(layout, lane)
    side = 1.0 if turn == "left" else -1.0
    if side not in layout.arms:
        raise UserError(f"turn {turn!r} needs a junction with an arm on the {turn} (layout {layout.kind!r})")
    if not -h < lane < 0:
        raise UserError(f"lane of a turn must be a lane on the right, in ({-h}, 0), got {lane}")
    if turn == "left":
        radius, begin, after = h - lane, lay.cross_x - h, lay.cross_length - h
    else:
        radius, begin = layout.corner_m + h + lane, lay.cross_x - h - layout.corner_m
        after = lay.cross_length - h - layout.corner_m
    if layout.bend_deg == 0:
        pieces = [Line(begin - _START_X), Arc(radius, 90.0 * side), Line(after)]
        return CentreLine(pieces, (_START_X, lane))
    lane_path = lane_line(layout, lane)  # after the bend its arc length runs ahead by a constant
    ahead = lane_path.length - centre_line(layout).length
    pieces = [*lane_path.head(begin - _START_X + ahead), Arc(radius, 90.0 * side), Line(after)]
    return CentreLine(pieces, lane_path.start, lane_path.heading_deg)


def crosswalk_starts(layout: RoadLayout) -> dict[str, list[float]]:
    """Where each crosswalk starts, metres of centre line: {"main": [...]} along the main road and, at a
    junction, {"left": [...], "right": [...]} along each arm's line (from the junction's centre)."""
    if not layout.crosswalks:
        return {}
    if layout.kind == "curve":
        return {"main": [layout.crosswalk_m]}
    lay, rc = layout.street, layout.corner_m
    near = lay.cross_x - lay.half_road - rc - 1.0 - CROSSWALK_LENGTH - _START_X
    far = lay.cross_x + lay.half_road + rc + 1.0 - _START_X
    starts = {"main": [near, far]}
    for side in layout.arms:
        starts["left" if side > 0 else "right"] = [lay.half_road + rc + 1.0]
    return starts


def road(layout: RoadLayout = RoadLayout(), seed: int = 0) -> Mesh:
    """The static street of `layout` as one mesh (module docstring), buildings drawn from `seed`."""
    check_seed(seed)
    if not isinstance(layout, RoadLayout):
        raise UserError(f"layout must be a RoadLayout, got {type(layout).__name__}")
    if layout.kind == "straight":
        return street(layout.street, seed)
    draw = Uniforms(seed)
    rows = _curve_buildings(layout, draw) if layout.kind == "curve" else _junction_buildings(layout, draw)
    rows = [r for r in rows if r[0].shape[0]]
    if not rows:
        return _ground(layout)
    places = (torch.cat(column) for column in zip(*rows, strict=True))
    return Mesh.concatenate([_ground(layout), boxes_placed(*places).labelled(SemanticClass.BUILDING)])


@memoize(maxsize=16)
def _ground(layout: RoadLayout) -> Mesh:
    """Everything of a layout but its buildings (the same for every seed)."""
    crossings = crosswalk_starts(layout)
    if layout.kind == "curve":
        return Mesh.concatenate(_curve_ground(layout, crossings.get("main", [])))
    return Mesh.concatenate(_junction_ground(layout, crossings))


def _road_surface(
    line: CentreLine, start: float, stop: float, half: float, crossings, plain=()
) -> list[Mesh]:
    """The road along `line` from `start` to `stop`, lateral ±half: ROAD, but ROAD_PLAIN over the
    intervals `plain` and zebra stripes over CROSSWALK_LENGTH from each of `crossings`."""
    cuts = sorted({start, stop, *(c for c in crossings), *(c + CROSSWALK_LENGTH for c in crossings),
                   *(x for interval in plain for x in interval)})  # fmt: skip
    lateral = torch.tensor([-half, half], dtype=torch.float64)
    parts = []
    for a, b in zip(cuts, cuts[1:], strict=False):
        stations = line.stations(a, b)
        if any(lo <= a and b <= hi for lo, hi in plain):
            parts.append(
                ribbon(line, stations, lateral, 0.0, lateral, Material.ROAD_PLAIN, SemanticClass.ROAD)
            )
        elif any(c <= a and b <= c + CROSSWALK_LENGTH for c in crossings):
            parts += _zebra(line, stations, half)
        else:
            parts.append(
                ribbon(line, stations, lateral, 0.0, lateral + half, Material.ROAD, SemanticClass.ROAD)
            )
    return parts


def _zebra(line: CentreLine, stations: torch.Tensor, half: float) -> list[Mesh]:
    """The road over a crosswalk: bands of asphalt (its own uv) and stripes, whose faces have vertices of
    their own with uv held at PAINT_UV."""
    count = int((2 * half + STRIPE_GAP) // (STRIPE_WIDTH + STRIPE_GAP))
    margin = (2 * half - count * STRIPE_WIDTH - (count - 1) * STRIPE_GAP) / 2
    low = -half + margin + (STRIPE_WIDTH + STRIPE_GAP) * torch.arange(count, dtype=torch.float64)
    outer = torch.tensor([-half, half], dtype=torch.float64)
    edges = torch.cat((outer[:1], torch.stack((low, low + STRIPE_WIDTH), 1).view(-1), outer[1:]))
    band = ribbon(line, stations, edges, 0.0, edges + half, Material.ROAD, SemanticClass.ROAD)
    columns = edges.numel() - 1
    stripe = torch.arange(band.num_faces) // 2 % columns % 2 == 1  # the odd columns of quads
    used, inverse = torch.unique(band.faces[stripe], return_inverse=True)
    faces = band.faces.clone()
    faces[stripe] = inverse + band.verts.shape[0]
    verts = torch.cat((band.verts, band.verts[used]))
    paint = torch.tensor(PAINT_UV, dtype=torch.float64).expand(used.numel(), 2)
    uv = torch.cat((band.uv, paint))
    return [Mesh(verts, faces, uv, band.face_material, None, band.face_class)]


def _buildings(line: CentreLine, lay: StreetLayout, draw, side: float, stop: float, keep_out=(),
               max_depth: float = math.inf):  # fmt: skip
    """A row of buildings along `line` on `side`, fronts at half_road + sidewalk + setback from it
    (`building_places`)."""
    front = line.offset(side * (lay.half_road + lay.sidewalk + lay.setback))
    return building_places(front, building_row(draw, lay, stop, keep_out), side, max_depth)


def _curve_ground(layout: RoadLayout, crossings: list[float]) -> list[Mesh]:
    lay = layout.street
    line = centre_line(layout)
    parts = _road_surface(line, 0.0, line.length, lay.half_road, crossings)
    for side in (1.0, -1.0):
        parts += sidewalk_and_kerb(line, 0.0, line.length, side, lay)
    return parts


def _curve_buildings(layout: RoadLayout, draw) -> list:
    lay = layout.street
    line = centre_line(layout)
    front, rows = lay.half_road + lay.sidewalk + lay.setback, []
    inner = 1.0 if layout.angle_deg > 0 else -1.0  # the side of the arc's centre
    for side in (1.0, -1.0):
        reach = _INNER_REACH * (layout.radius_m - front) if side == inner else math.inf
        rows.append(_buildings(line, lay, draw, side, line.length - 20 - front, (), reach))
    return rows


def _corner(layout: RoadLayout, sx: float, sy: float) -> list[Mesh]:
    """The kerb, sidewalk and road fill of the junction corner on the quadrant (sx, sy) (+1: ahead of the
    junction's centre / to its left): a quarter circle of radius corner_m tangent to both roads' edges."""
    lay, rc = layout.street, layout.corner_m
    h, sw, kh, cx = lay.half_road, lay.sidewalk, lay.kerb_height, lay.cross_x
    angle = -90.0 * sx * sy
    start, heading = _placed(layout, cx + sx * (h + rc), sy * h, 0.0 if sx < 0 else 180.0)
    line = CentreLine([Arc(rc, angle)], start, heading)
    stations = line.stations()
    road_left = angle < 0  # turning right, the circle's centre is on the right, the road on the left
    across = torch.tensor([-sw, 0.0] if road_left else [0.0, sw], dtype=torch.float64)
    top = ribbon(line, stations, across, kh, across - across[0], Material.SIDEWALK, SemanticClass.SIDEWALK)
    heights = (kh, 0.0) if road_left else (0.0, kh)
    kerb = ribbon(line, stations, [0.0, 0.0], heights, heights, Material.KERB, SemanticClass.SIDEWALK)
    rim = line.point(stations)
    corner = torch.tensor(_placed(layout, cx + sx * h, sy * h, 0.0)[0], dtype=torch.float64)
    turning = (rim[0] - corner)[0] * (rim[-1] - corner)[1] - (rim[0] - corner)[1] * (rim[-1] - corner)[0]
    fill = fan(corner, rim.flip(0) if turning > 0 else rim, Material.ROAD_PLAIN, SemanticClass.ROAD)
    return [top, kerb, fill]


def _junction_ground(layout: RoadLayout, crossings: dict[str, list[float]]) -> list[Mesh]:
    lay, rc = layout.street, layout.corner_m
    h = lay.half_road
    line = centre_line(layout)
    at = lay.cross_x - _START_X  # the junction's centre along the main road
    plain = [(at - h, at + h)] if layout.kind == "x_junction" else []
    parts = _road_surface(line, 0.0, line.length, h, crossings.get("main", []), plain)
    for side in (1.0, -1.0):
        if side in layout.arms:
            parts += sidewalk_and_kerb(line, 0.0, at - h - rc, side, lay)
            parts += sidewalk_and_kerb(line, at + h + rc, line.length, side, lay)
        else:
            parts += sidewalk_and_kerb(line, 0.0, line.length, side, lay)
    for side in layout.arms:
        arm = _arm_line(layout, side)
        parts += _road_surface(arm, h, arm.length, h, crossings.get("left" if side > 0 else "right", []))
        for arm_side in (1.0, -1.0):
            parts += sidewalk_and_kerb(arm, h + rc, arm.length, arm_side, lay)
        parts += [*_corner(layout, 1.0, side), *_corner(layout, -1.0, side)]
    return parts


def _junction_buildings(layout: RoadLayout, draw) -> list:
    lay = layout.street
    line = centre_line(layout)
    at = lay.cross_x - _START_X
    front = lay.half_road + lay.sidewalk + lay.setback
    inner = math.copysign(1.0, layout.bend_deg) if layout.bend_deg else 0.0  # the bend's centre's side
    rows = []
    for side in (1.0, -1.0):
        keep_out = [(at - front - 1, at + front + 1)] if side in layout.arms else []
        reach = _INNER_REACH * (layout.radius_m - front) if side == inner else math.inf
        rows.append(_buildings(line, lay, draw, side, line.length - 20 - front, keep_out, reach))
    clear = front + lay.building_depth[1] + 1  # past the main road's buildings
    for side in layout.arms:
        arm = _arm_line(layout, side)
        for arm_side in (1.0, -1.0):
            rows.append(_buildings(arm, lay, draw, arm_side, arm.length - 10, [(0.0, clear)]))
    return rows
