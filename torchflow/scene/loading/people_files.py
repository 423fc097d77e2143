"""People in scene files: objects of `kind = "pedestrian"` and `kind = "cyclist"`, built by
`torchflow.scene.builders.people.pedestrian` and `torchflow.scene.builders.cyclists.cyclist`.

Such an object walks or rides a straight line from `start` along `heading_deg` at `speed` (its own
trajectory, matched to its cycle, so it takes no `trajectory` table); its looks come from `seed` and,
for a pedestrian, optionally `height`, `build` and the colours `skin`, `shirt`, `trousers`, `shoes`. The
keys are documented in scenes/README.md.
"""

from __future__ import annotations

from torchflow.scene.builders.body import Looks
from torchflow.scene.builders.cyclists import cyclist
from torchflow.scene.builders.people import pedestrian, random_looks
from torchflow.scene.loading.schema import Table
from torchflow.scene.scene import SceneObject

__all__ = ["PEOPLE_KINDS", "read_person"]


def _path(table: Table, speed: float) -> dict:
    return {
        "start": table.vector("start", 3),
        "heading_deg": table.number("heading_deg", 0.0),
        "speed": table.number("speed", speed, minimum=0.0, expected="a speed in m/s >= 0"),
        "phase": table.number("phase", 0.0, minimum=0.0, expected="a fraction of the cycle in [0, 1)"),
    }


def _pedestrian(table: Table, name: str, object_id: int) -> SceneObject:
    seed = table.integer("seed", 0, minimum=0)
    height, build, drawn = random_looks(seed)
    colours = {
        key: table.vector(key, 3, getattr(drawn, key), low=0.0, high=1.0)
        for key in ("skin", "shirt", "trousers", "shoes")
    }
    looks = Looks(**colours)
    height = table.number("height", height, positive=True)
    build = table.number("build", build, positive=True)
    path = _path(table, 1.4)
    return table.build("kind", pedestrian, name, object_id, height=height, build=build, looks=looks, **path)


def _cyclist(table: Table, name: str, object_id: int) -> SceneObject:
    seed = table.integer("seed", 0, minimum=0)
    gear = table.vector("gear", 2, (44, 16), positive=True)
    if not all(g == int(g) for g in gear):
        raise table.error("gear", "two positive whole numbers of teeth [chainring, sprocket]", list(gear))
    path = _path(table, 5.0)
    return table.build("kind", cyclist, name, object_id, gear=(int(gear[0]), int(gear[1])), seed=seed, **path)


PEOPLE_KINDS = {"pedestrian": _pedestrian, "cyclist": _cyclist}
"""The object kinds of people: kind -> the reader of its keys."""


def read_person(table: Table, name: str, object_id: int) -> SceneObject:
    """The person an object's table describes (its `kind` one of `PEOPLE_KINDS`); a `trajectory` or
    `parts` table there is refused (the person's path is its `start`, `heading_deg` and `speed`)."""
    kind = table.choice("kind", tuple(PEOPLE_KINDS))
    for key in ("trajectory", "parts", "mesh"):
        if table.has(key):
            raise table.error(key, f"no {key} on a {kind}: it moves from start along heading_deg at speed")
    obj = PEOPLE_KINDS[kind](table, name, object_id)
    table.finish()
    return obj
