"""The people of the random preset (`RandomRanges.pedestrians` and `RandomRanges.cyclists`): pedestrians
walking along the sidewalks or across the road ahead of the camera, and cyclists riding along the road
or across it on the cross road (`torchflow.scene.builders.people`, `torchflow.scene.builders.cyclists`).

The draws come from a generator of their own, seeded by (seed, index), so that turning people on leaves
every other draw of the pair (vehicles, camera, furniture, ...) as it was.
"""

from __future__ import annotations

import hashlib

import torch

from torchflow.errors import UserError
from torchflow.scene.builders.cyclists import cyclist
from torchflow.scene.builders.people import pedestrian
from torchflow.scene.scene import SceneObject
from torchflow.scene.urban import StreetLayout

__all__ = [
    "CYCLIST_SPEEDS",
    "MAX_PEOPLE",
    "PEDESTRIAN_SPEEDS",
    "PEOPLE_LIMITS",
    "PEOPLE_VIEW",
    "street_people",
]

MAX_PEOPLE = 12
PEOPLE_LIMITS = {"pedestrians": (0, MAX_PEOPLE), "cyclists": (0, MAX_PEOPLE)}
"""The inclusive bounds of `RandomRanges.pedestrians` and `.cyclists` (ints)."""
PEOPLE_VIEW = (6.0, 40.0)
"""How far ahead of the camera's start (along x, metres) people are placed: where the camera sees them."""
PEDESTRIAN_SPEEDS = (0.8, 1.8)
CYCLIST_SPEEDS = (3.0, 7.0)
"""The ranges (m/s) the walking and riding speeds are drawn from, uniformly."""
_PER_PERSON = 6  # uniforms per person: path, side, along, across, speed, looks (seed; its fraction: phase)


def _count(bounds: tuple[int, int], u: float, key: str) -> int:
    low, high = bounds
    if not (
        isinstance(bounds, tuple) and len(bounds) == 2 and all(type(b) is int for b in bounds)
        and 0 <= low <= high <= MAX_PEOPLE
    ):  # fmt: skip
        raise UserError(
            f"RandomRanges.{key} must be a tuple (min, max) of ints in 0-{MAX_PEOPLE}, got {bounds!r}"
        )
    return min(low + int(u * (high - low + 1)), high)


def _off_the_cross_road(x: float, lay: StreetLayout) -> float:
    """`x`, moved past the cross road's far edge where it falls on the cross road (no sidewalk there)."""
    lo, hi = lay.cross_x - lay.cross_width / 2 - 1.0, lay.cross_x + lay.cross_width / 2 + 1.0
    return hi + (x - lo) if lo < x < hi else x


def street_people(seed: int, index: int, ranges, camera_x: float, first_id: int) -> list[SceneObject]:
    """The pedestrians and cyclists of pair `index` of `seed`: a function of (seed, index, the two
    ranges, camera_x).

    Their numbers are drawn from `ranges.pedestrians` and `ranges.cyclists` (inclusive). A pedestrian
    either walks along a sidewalk (either side, either way, on the sidewalk's top 0.5 m or more from the
    kerb and the sidewalk's back edge, beside the cross road rather than on it) or crosses the road
    (either way, from anywhere across it at t = 0), `PEOPLE_VIEW` ahead of `camera_x`, at a speed from
    `PEDESTRIAN_SPEEDS`. A cyclist either rides along the road 0.8 m from the kerb on the right of its
    direction (the camera's lane is y < 0), `PEOPLE_VIEW` ahead, or crosses on the cross road, at a speed
    from `CYCLIST_SPEEDS`. Each draws its builder's seed (looks) and the phase of its cycle. Person k
    has the id first_id + k, the pedestrians first.

    Args:
        seed, index: the pair's seed and index.
        ranges: a `torchflow.scene.random_ranges.RandomRanges` (its `pedestrians` and `cyclists`).
        camera_x: the camera's start along the road, metres.
        first_id: the first person's object id.
    """
    fold = hashlib.blake2b(f"people:{seed}:{index}".encode(), digest_size=4).digest()
    gen = torch.Generator().manual_seed(int.from_bytes(fold, "little"))
    u = torch.rand(2 + 2 * _PER_PERSON * MAX_PEOPLE, generator=gen, dtype=torch.float64).tolist()
    walkers = _count(ranges.pedestrians, u[0], "pedestrians")
    riders = _count(ranges.cyclists, u[1], "cyclists")
    lay = StreetLayout()
    near, far = camera_x + PEOPLE_VIEW[0], camera_x + PEOPLE_VIEW[1]
    objects = []
    for k in range(walkers + riders):
        block = k if k < walkers else MAX_PEOPLE + k - walkers  # the cyclists' draws after all walkers'
        kind, side, along, across, speed_u, looks = u[2 + _PER_PERSON * block : 2 + _PER_PERSON * (block + 1)]
        sign = 1.0 if side < 0.5 else -1.0
        x = near + (far - near) * along
        looks_seed, phase = min(int(looks * 1000), 999), looks * 1000 % 1.0
        name, object_id = f"{'pedestrian' if k < walkers else 'cyclist'}-{k + 1}", first_id + k
        if k < walkers:
            speed = PEDESTRIAN_SPEEDS[0] + (PEDESTRIAN_SPEEDS[1] - PEDESTRIAN_SPEEDS[0]) * speed_u
            if kind < 0.5:  # along a sidewalk
                y = sign * (lay.half_road + 0.5 + (lay.sidewalk - 1.0) * across)
                start, heading = (
                    (_off_the_cross_road(x, lay), y, lay.kerb_height),
                    0.0 if kind < 0.25 else 180.0,
                )
            else:  # across the road, on the road
                y = (lay.half_road - 0.3) * (2 * across - 1)
                start, heading = (x, y, 0.0), 90.0 * sign
            objects.append(pedestrian(name, object_id, start, heading, speed, seed=looks_seed, phase=phase))
            continue
        speed = CYCLIST_SPEEDS[0] + (CYCLIST_SPEEDS[1] - CYCLIST_SPEEDS[0]) * speed_u
        if kind < 0.5:  # along the road, keeping right
            start, heading = (x, -sign * (lay.half_road - 0.8), 0.0), 0.0 if sign > 0 else 180.0
        else:  # across, on the cross road
            y = sign * (lay.half_road + 2.0 + 10.0 * across)
            start, heading = (lay.cross_x - sign * 1.5, y, 0.0), -90.0 * sign
        objects.append(cyclist(name, object_id, start, heading, speed, seed=looks_seed, phase=phase))
    return objects
