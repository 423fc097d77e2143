"""The street furniture of the random preset (`RandomRanges.furniture`): trees, poles, street lights,
signs, traffic lights, benches, bins and fences of `torchflow.scene.builders`, standing on the sidewalks.

The draws come from a generator of their own, seeded by (seed, index), so that turning furniture on
leaves every other draw of the pair (vehicles, camera, sun, ...) as it was.
"""

from __future__ import annotations

import hashlib
import math

import torch

from torchflow.caches import memoize
from torchflow.scene import builders
from torchflow.scene.mesh import Mesh
from torchflow.scene.scene import SceneObject
from torchflow.scene.trajectory import Static
from torchflow.scene.urban import StreetLayout

__all__ = ["FURNITURE_KINDS", "FURNITURE_VIEW", "MAX_FURNITURE", "street_furniture"]

MAX_FURNITURE = 24
FURNITURE_KINDS = ("tree", "pole", "street_light", "traffic_sign", "traffic_light", "bench", "bin", "fence")
"""The kinds drawn, each equally likely: the builders of `torchflow.scene.builders` of these names."""
FURNITURE_VIEW = (8.0, 50.0)
"""How far ahead of the camera's start (along x, metres) the furniture stands: where the camera sees it."""
FENCE_LENGTH = 4.0
_MARGIN = 0.3  # the base's distance from the kerb and from the sidewalk's back edge, metres
# Each kind's base along the road about its origin once placed, (behind, ahead) in metres: a bench's
# length turns along the road, a fence runs along it from its origin.
_ALONG = {"bench": (-0.9, 0.9), "fence": (-0.04, FENCE_LENGTH + 0.04)}
_SEEDED = ("tree", "traffic_sign")


@memoize(maxsize=32)
def _mesh(kind: str, seed: int) -> Mesh:
    build = getattr(builders, kind)
    if kind == "fence":
        return build(length=FENCE_LENGTH)
    return build(seed=seed) if kind in _SEEDED else build()


def _intervals(low: float, high: float, base: tuple[float, float], lay: StreetLayout, breaks):
    """The parts of [low, high] along x where an item whose base spans `base` (behind, ahead of its
    origin) stands wholly on a sidewalk (they stop at the `breaks`, increasing (min, max) intervals of x
    without sidewalk), as a list of (min, max)."""
    behind, ahead = base
    edges = [-5.0, *(x for interval in breaks for x in interval), lay.length - 5.0]
    parts = list(zip(edges[::2], edges[1::2], strict=True))
    parts = [(max(low, a - behind), min(high, b - ahead)) for a, b in parts]
    return [(a, b) for a, b in parts if b > a]


def _along(intervals: list[tuple[float, float]], u: float) -> float:
    """The x at `u` in [0, 1) of the union of `intervals`, uniformly by length."""
    total = sum(b - a for a, b in intervals)
    rest = u * total
    for a, b in intervals:
        if rest < b - a:
            return a + rest
        rest -= b - a
    return intervals[-1][1]


def street_furniture(
    seed: int, index: int, count: tuple[int, int], camera_x: float, first_id: int, breaks=None
) -> list[SceneObject]:
    """The street furniture of pair `index` of `seed`: a function of (seed, index, count, camera_x).

    Their number is drawn from `count` (inclusive); each item's kind from `FURNITURE_KINDS`, its side
    (either sidewalk of the default `StreetLayout`), its place across the sidewalk (its base at least
    0.3 m from the kerb and from the sidewalk's back edge, before the building line) and along the road
    (`FURNITURE_VIEW` ahead of `camera_x`, where the sidewalk runs, its whole base on it; the whole street
    where none of it does) and, for trees and signs, its builder's seed. It stands on the sidewalk's top
    (z = kerb_height), static, facing the road (a fence runs along it). Item k has the id first_id + k.

    Args:
        seed, index: the pair's seed and index.
        count: (min, max) number of items, ints with 0 <= min <= max <= MAX_FURNITURE.
        camera_x: the camera's start along the road, metres.
        first_id: the first item's object id.
        breaks: {side: [(min, max), ...]}, the increasing intervals of x where the sidewalk on side +1
            (left) and -1 (right) is broken (a street layout's junction, `random_roads.sidewalk_breaks`);
            None: the default `StreetLayout`'s cross road on both sides.
    """
    fold = hashlib.blake2b(f"furniture:{seed}:{index}".encode(), digest_size=4).digest()
    gen = torch.Generator().manual_seed(int.from_bytes(fold, "little"))
    u = torch.rand(1 + 5 * MAX_FURNITURE, generator=gen, dtype=torch.float64).tolist()
    n = min(count[0] + int(u[0] * (count[1] - count[0] + 1)), count[1])
    lay = StreetLayout()
    cross = [(lay.cross_x - lay.cross_width / 2, lay.cross_x + lay.cross_width / 2)]
    breaks = {1.0: cross, -1.0: cross} if breaks is None else breaks
    objects = []
    for k in range(n):
        u_kind, u_side, u_across, u_along, u_seed = u[1 + 5 * k : 6 + 5 * k]
        kind = FURNITURE_KINDS[min(int(u_kind * len(FURNITURE_KINDS)), len(FURNITURE_KINDS) - 1)]
        side = 1.0 if u_side < 0.5 else -1.0
        base = _ALONG.get(kind, (-0.3, 0.3))
        low, high = camera_x + FURNITURE_VIEW[0], camera_x + FURNITURE_VIEW[1]
        gaps = breaks[side]
        intervals = _intervals(low, high, base, lay, gaps) or _intervals(-math.inf, math.inf, base, lay, gaps)
        x = _along(intervals, u_along)
        y = side * (lay.half_road + _MARGIN + (lay.sidewalk - 2 * _MARGIN) * u_across)
        yaw = 0.0 if kind == "fence" else -90.0 * side  # +x of the item looks at the road
        mesh = _mesh(kind, min(int(u_seed * 1000), 999) if kind in _SEEDED else 0)
        trajectory = Static(position=(x, y, lay.kerb_height), yaw_deg=yaw)
        objects.append(SceneObject(f"{kind}-{k + 1}", mesh, first_id + k, trajectory))
    return objects
