"""The street layouts of the random preset (`RandomRanges.roads`, a `RoadRanges`): the straight street, a
curve, a T or an X junction of `torchflow.scene.builders.roads`, the camera driving its lane through them.

The draws come from a generator of their own, seeded by (seed, index), so that drawing a layout leaves
every other draw of the pair (vehicles, camera, sun, furniture, ...) as it was: `RoadRanges.layouts`
left at ("straight",) gives today's street exactly, and a pair that draws "straight" among other layouts
is the pair the preset gives without them.

What the other draws become on a drawn layout (`on_layout`): the camera drives the layout's route from
where it started (its arc length along the route = start_x + 5, the straight street's start at x = -5)
at the drawn speed and height, with the drawn perturbation (`torchflow.scene.paths.Swaying`); at a
junction its route (straight on, left, right: those the junction has) is drawn too. On a curve the street
is bent onto the curve: what stood or drove at (x, y) of the straight street stands or drives at arc
length x + 5 and lateral offset y along the curved centre line (vehicles become `LanePath`s in their
lanes, at their speed, their wheels rolling and steering on the bent paths; furniture stays on the
sidewalks, turned with the road), and the crossing car, which has no cross road there, is left out. At a
junction the main road is the straight street's, so vehicles keep their paths (the crossing car crosses
on the X junction's crossing road; on a T junction it comes down the arm's lane and turns right into the
far lane of the main road, its wheels steering through the turn) and furniture stops where the junction
breaks the sidewalks (`sidewalk_breaks`).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace

import torch

from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene.builders.roads import LAYOUTS, ROUTES, RoadLayout, lane_line, road, route
from torchflow.scene.mesh import Mesh
from torchflow.scene.parts import PartMotion
from torchflow.scene.paths import Arc, CentreLine, LanePath, Line, Swaying
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import CameraAxes, ConstantVelocity, OnboardCamera, Static, Trajectory

__all__ = ["RoadDraw", "RoadRanges", "draw_road", "on_layout", "road_mesh", "sidewalk_breaks"]

_START_X = -5.0


@dataclass(frozen=True)
class RoadDraw:
    """The layout drawn for one pair and the route the camera drives through it (one of `ROUTES`)."""

    layout: RoadLayout
    turn: str


@dataclass(frozen=True)
class RoadRanges:
    """What `RandomRanges.roads` draws (module docstring); the default draws today's street only.

    Attributes:
        layouts: the layouts drawn from, each equally likely: a non-empty tuple of `roads.LAYOUTS`.
        curve_radius_m: (min, max) centre-line radius of a curve, metres, in [20, 1000].
        curve_angle_deg: (min, max) of how far a curve turns, degrees in [1, 180] (left or right, even odds).
        crosswalks: zebra crosswalks on curves (mid-block) and at junctions.
    """

    layouts: tuple[str, ...] = ("straight",)
    curve_radius_m: tuple[float, float] = (25.0, 80.0)
    curve_angle_deg: tuple[float, float] = (30.0, 90.0)
    crosswalks: bool = False

    def __post_init__(self):
        layouts = self.layouts
        if not (isinstance(layouts, tuple) and layouts and all(k in LAYOUTS for k in layouts)):
            raise UserError(f"RoadRanges.layouts must be a non-empty tuple of {LAYOUTS}, got {layouts!r}")
        if type(self.crosswalks) is not bool:
            raise UserError(f"RoadRanges.crosswalks must be a bool, got {self.crosswalks!r}")
        for name, low, high in (("curve_radius_m", 20.0, 1000.0), ("curve_angle_deg", 1.0, 180.0)):
            value = getattr(self, name)
            ok = (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
                and low <= value[0] <= value[1] <= high
            )
            if not ok:
                raise UserError(
                    f"RoadRanges.{name} must be a tuple (min, max) of numbers with {low} <= min <= max <= "
                    f"{high}, got {value!r}"
                )


def draw_road(seed: int, index: int, ranges: RoadRanges) -> RoadDraw | None:
    """The layout of pair `index` of `seed` from `ranges`, or None where it draws
    "straight" (today's street): each of `ranges.layouts` equally likely; a curve's radius and the size of
    its turn from `curve_radius_m` and `curve_angle_deg`, its direction (left or right) even odds;
    crosswalks where `ranges.crosswalks`; at a junction the camera's route, each of the junction's
    equally likely."""
    if not isinstance(ranges, RoadRanges):
        raise UserError(f"RandomRanges.roads must be a RoadRanges, got {type(ranges).__name__}")
    if ranges.layouts == ("straight",):
        return None
    fold = hashlib.blake2b(f"roads:{seed}:{index}".encode(), digest_size=4).digest()
    gen = torch.Generator().manual_seed(int.from_bytes(fold, "little"))
    u_kind, u_radius, u_angle, u_side, u_turn = torch.rand(5, generator=gen, dtype=torch.float64).tolist()
    kind = ranges.layouts[min(int(u_kind * len(ranges.layouts)), len(ranges.layouts) - 1)]
    if kind == "straight":
        return None
    low, high = ranges.curve_radius_m
    radius = low + (high - low) * u_radius
    low, high = ranges.curve_angle_deg
    angle = (low + (high - low) * u_angle) * (1.0 if u_side < 0.5 else -1.0)
    layout = RoadLayout(kind, radius_m=radius, angle_deg=angle, crosswalks=ranges.crosswalks)
    turns = [t for t in ROUTES if t == "straight" or (1.0 if t == "left" else -1.0) in layout.arms]
    return RoadDraw(layout, turns[min(int(u_turn * len(turns)), len(turns) - 1)])


def road_mesh(draw: RoadDraw | None, seed: int) -> Mesh:
    """The street of the drawn layout (None: today's straight street), buildings drawn from `seed`."""
    return _road(RoadLayout() if draw is None else draw.layout, seed)


@memoize(maxsize=32)
def _road(layout: RoadLayout, seed: int) -> Mesh:
    return road(layout, seed)


def sidewalk_breaks(draw: RoadDraw | None) -> dict[float, list[tuple[float, float]]] | None:
    """{side: [(min, max)]}: where along x the main road's sidewalk on side +1 (left) / -1 (right) stops
    (a junction's arm and its kerb corners; a curve's sidewalks run unbroken, in arc length - 5); None
    (the default street's cross road, `street_furniture`'s default) for today's street."""
    if draw is None:
        return None
    layout = draw.layout
    lay, reach = layout.street, layout.street.half_road + layout.corner_m
    gap = [(lay.cross_x - reach, lay.cross_x + reach)]
    return {side: gap if side in layout.arms else [] for side in (1.0, -1.0)}


def _bent(layout: RoadLayout, trajectory: Trajectory) -> Trajectory | None:
    """A trajectory of the straight street (a `Static` or a `ConstantVelocity` along ±x) on the curve;
    None for one that crosses the road."""
    if isinstance(trajectory, Static):
        s, lateral = trajectory.position[0] - _START_X, trajectory.position[1]
        x, y = lane_line(layout, 0.0).point(torch.tensor(s, dtype=torch.float64), lateral).tolist()
        _, _, heading = lane_line(layout, 0.0).at(torch.tensor(s, dtype=torch.float64))
        yaw = trajectory.yaw_deg + math.degrees(float(heading))
        return Static((x, y, trajectory.position[2]), yaw, trajectory.pitch_deg, trajectory.roll_deg)
    if isinstance(trajectory, ConstantVelocity):
        vx, vy, vz = trajectory.velocity
        if vy != 0 or vz != 0:
            return None
        x0, lateral, z = trajectory.start
        return LanePath(lane_line(layout, lateral), abs(vx), x0 - _START_X, z, reverse=vx < 0)
    raise UserError(f"cannot bend a {type(trajectory).__name__} onto a curve")


def _on(obj: SceneObject, trajectory: Trajectory) -> SceneObject:
    """`obj` on `trajectory`, the parts that roll on its trajectory (a built vehicle's wheels) rolling on
    the new one (`PartMotion.on`), so that the front wheels steer with the curvature it drives."""
    deformation = obj.deformation
    if isinstance(deformation, PartMotion):
        deformation = deformation.on(trajectory)
    return replace(obj, trajectory=trajectory, deformation=deformation)


def _turning_right(layout: RoadLayout, crossing: ConstantVelocity) -> LanePath:
    """The crossing car of a T junction: down the arm's lane from where it started, turning right on the
    arc concentric with the kerb corner into the far lane of the main road (towards -x), at its speed."""
    lay, rc = layout.street, layout.corner_m
    h, y0 = lay.half_road, crossing.start[1]
    lead = h + rc + 20.0  # the path starts 20 m up the arm from the turn
    line = CentreLine(
        [Line(20.0), Arc(rc + h / 2, -90.0), Line(lay.length)], (lay.cross_x - h / 2, lead), -90.0
    )
    return LanePath(line, abs(crossing.velocity[1]), lead - y0, crossing.start[2])


def on_layout(
    draw: RoadDraw | None, objects: list[SceneObject], camera: OnboardCamera
) -> tuple[list[SceneObject], Trajectory]:
    """The objects and camera of a straight-street pair moved onto the drawn layout (module docstring):
    the street object (the first) is kept as given (its mesh already the layout's); None (today's
    street) returns them as they are."""
    if draw is None:
        return objects, camera
    layout = draw.layout
    x0, lane, height = camera.start
    body = LanePath(route(layout, draw.turn, lane), camera.speed, x0 - _START_X, height)
    sway = Swaying(body, camera.yaw_amplitude_deg, camera.pitch_amplitude_deg, camera.period_s)
    if layout.kind == "t_junction":  # the crossing car comes out of the arm and turns right
        objects = [_on(o, _turning_right(layout, o.trajectory)) if o.name == "crossing" else o
                   for o in objects]  # fmt: skip
    if layout.kind != "curve":
        return objects, CameraAxes(sway)
    moved = [objects[0]]
    for obj in objects[1:]:
        trajectory = _bent(layout, obj.trajectory)
        if trajectory is not None:
            moved.append(_on(obj, trajectory))
    return moved, CameraAxes(sway)
