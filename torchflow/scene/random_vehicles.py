"""The vehicles of the random preset: today's low-poly car (`box_car`), or vehicles built by
`torchflow.scene.builders.vehicles` (`RandomRanges.vehicle_kinds`: cars, vans, buses, trucks with turning
wheels, on the trajectories the preset draws), and parked vehicles along the kerbs (`RandomRanges.parked`);
`street_vehicles` applies both to a pair's objects.

The draws come from generators of their own, seeded by (seed, index), so that turning them on leaves
every other draw of the pair (vehicles' paths, camera, sun, furniture, ...) as it was.
"""

from __future__ import annotations

import hashlib

import torch

from torchflow.caches import memoize
from torchflow.errors import UserError
from torchflow.scene.builders.vehicles import VEHICLE_KINDS, Vehicle, build_vehicle
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import Static
from torchflow.scene.urban import StreetLayout, vehicle

__all__ = [
    "MAX_PARKED",
    "PARKED_GAP",
    "PARKED_VIEW",
    "VEHICLE_FIELDS",
    "box_car",
    "check_vehicle_field",
    "parked_vehicles",
    "street_vehicles",
    "with_kinds",
]

MAX_PARKED = 16
PARKED_VIEW = 4.0
"""How far ahead of the camera's start (along x, metres) the first parked vehicle of each side starts."""
PARKED_GAP = (1.0, 6.0)
"""The (min, max) gap in metres between neighbouring parked vehicles of one side, drawn uniformly."""
_KERB_GAP = 0.3  # a parked vehicle's side from the kerb's edge, metres


def _generator(stream: str, seed: int, index: int) -> torch.Generator:
    fold = hashlib.blake2b(f"{stream}:{seed}:{index}".encode(), digest_size=4).digest()
    return torch.Generator().manual_seed(int.from_bytes(fold, "little"))


@memoize(maxsize=64)
def _built(kind: str, seed: int) -> Vehicle:
    return build_vehicle(kind, seed)


@memoize(maxsize=16)
def box_car(paint: int, scale: float = 1.0):
    """The random preset's car when `RandomRanges.vehicle_kinds` is None: `urban.vehicle` scaled from
    4.2 × 1.8 × 1.5 m, in `paint`."""
    return vehicle(4.2 * scale, 1.8 * scale, 1.5 * scale, paint=paint)


VEHICLE_FIELDS = ("vehicle_kinds", "parked")
"""The fields of `RandomRanges` this module reads (`check_vehicle_field` checks them)."""


def check_vehicle_field(name: str, value) -> bool:
    """True after checking `RandomRanges.<name>` (one of `VEHICLE_FIELDS`): vehicle_kinds None or a
    non-empty tuple of `VEHICLE_KINDS`, parked a tuple (min, max) of ints, 0 <= min <= max <= MAX_PARKED.

    Raises:
        UserError: naming RandomRanges.<name>, when it is not.
    """
    if name == "vehicle_kinds":
        if value is None or (isinstance(value, tuple) and value and all(k in VEHICLE_KINDS for k in value)):
            return True
        raise UserError(
            f"RandomRanges.vehicle_kinds must be None or a non-empty tuple of kinds from {VEHICLE_KINDS}, "
            f"got {value!r}"
        )
    if (
        isinstance(value, tuple)
        and len(value) == 2
        and all(type(v) is int for v in value)
        and 0 <= value[0] <= value[1] <= MAX_PARKED
    ):
        return True
    raise UserError(
        f"RandomRanges.parked must be a tuple (min, max) of ints with 0 <= min <= max <= {MAX_PARKED}, "
        f"got {value!r}"
    )


def street_vehicles(objects: list, seed: int, index: int, ranges, start_x: float, moving: int) -> list:
    """A random pair's `objects` (the street, then its `moving` vehicles, then anything else) with the
    moving vehicles rebuilt as `ranges.vehicle_kinds` (`with_kinds`) unless it is None, and
    `ranges.parked` parked vehicles appended (`parked_vehicles`, of the same kinds, or any of
    `VEHICLE_KINDS`), the ids following the last object's."""
    objects = list(objects)
    if ranges.vehicle_kinds is not None:
        objects[1 : 1 + moving] = with_kinds(objects[1 : 1 + moving], seed, index, ranges.vehicle_kinds)
    if ranges.parked != (0, 0):
        first = max(o.object_id for o in objects) + 1
        kinds = ranges.vehicle_kinds or VEHICLE_KINDS
        objects += parked_vehicles(seed, index, ranges.parked, start_x, first, kinds)
    return objects


def _pick(kinds: tuple[str, ...], u_kind: float, u_seed: float) -> Vehicle:
    kind = kinds[min(int(u_kind * len(kinds)), len(kinds) - 1)]
    return _built(kind, min(int(u_seed * 1000), 999))


def with_kinds(
    objects: list[SceneObject], seed: int, index: int, kinds: tuple[str, ...]
) -> list[SceneObject]:
    """The moving vehicles `objects` rebuilt as vehicles of `kinds` (each kind equally likely, its builder's
    seed in 0-999, both drawn per vehicle from (seed, index)), each on its own trajectory with its wheels
    rolling and the front ones steering (`Vehicle.scene_object`); names and ids kept."""
    u = torch.rand(2 * len(objects), generator=_generator("vehicle-kinds", seed, index), dtype=torch.float64)
    u = u.tolist()
    return [
        _pick(kinds, u[2 * k], u[2 * k + 1]).scene_object(obj.name, obj.object_id, obj.trajectory)
        for k, obj in enumerate(objects)
    ]


def parked_vehicles(
    seed: int,
    index: int,
    count: tuple[int, int],
    camera_x: float,
    first_id: int,
    kinds: tuple[str, ...] = VEHICLE_KINDS,
    layout: StreetLayout | None = None,
) -> list[SceneObject]:
    """Parked vehicles of pair `index` of `seed`: a function of (seed, index, count, camera_x, kinds).

    Their number is drawn from `count` (inclusive); each one's side (either sidewalk), kind (of `kinds`)
    and builder's seed, and the gap before it (`PARKED_GAP`). On each side they stand in a row along the
    kerb from `PARKED_VIEW` ahead of `camera_x`, nose in the direction of that side's traffic (+x on the
    right, -x on the left), their side 0.3 m from the kerb's edge, on the sidewalk's top (z =
    kerb_height), clear of the cross road; a vehicle that would pass the street's end is left out. They
    are static: rigid, wheels still. Vehicle k has the id first_id + k (of those kept).

    Args:
        seed, index: the pair's seed and index.
        count: (min, max) number of vehicles, ints with 0 <= min <= max <= MAX_PARKED.
        camera_x: the camera's start along the road, metres.
        first_id: the first vehicle's object id.
        kinds: the kinds drawn from.
        layout: the street (default `StreetLayout()`).
    """
    layout = StreetLayout() if layout is None else layout
    u = torch.rand(1 + 4 * MAX_PARKED, generator=_generator("parked", seed, index), dtype=torch.float64)
    u = u.tolist()
    n = min(count[0] + int(u[0] * (count[1] - count[0] + 1)), count[1])
    cross = (layout.cross_x - layout.cross_width / 2, layout.cross_x + layout.cross_width / 2)
    end = layout.length - 5.0
    ahead = {1.0: camera_x + PARKED_VIEW, -1.0: camera_x + PARKED_VIEW}
    objects = []
    for k in range(n):
        u_side, u_kind, u_seed, u_gap = u[1 + 4 * k : 5 + 4 * k]
        side = 1.0 if u_side < 0.5 else -1.0
        built = _pick(kinds, u_kind, u_seed)
        length, width, _ = built.size
        back = ahead[side] + PARKED_GAP[0] + (PARKED_GAP[1] - PARKED_GAP[0]) * u_gap
        if back < cross[1] and back + length > cross[0]:
            back = cross[1] + PARKED_GAP[0]
        ahead[side] = back + length
        if back + length > end:
            continue
        y = side * (layout.half_road + _KERB_GAP + width / 2)
        trajectory = Static((back + length / 2, y, layout.kerb_height), yaw_deg=0.0 if side < 0 else 180.0)
        name = f"parked-{built.kind}-{k + 1}"
        objects.append(built.scene_object(name, first_id + len(objects), trajectory))
    return objects
