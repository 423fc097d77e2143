"""The street layouts of scene files: the `[road]` table (`torchflow.scene.builders.roads`) and the
trajectories of type "lane" that drive along its routes (`torchflow.scene.paths.LanePath`).

The keys are documented in scenes/README.md; `torchflow.scene.loading.scene_files.load_scene` calls
`read_road` for `[road]` and `lane_trajectory` for a trajectory of type "lane".
"""

from __future__ import annotations

from dataclasses import dataclass

from torchflow.scene.builders.roads import LAYOUTS, ROUTES, RoadLayout, road, route
from torchflow.scene.loading.schema import Table
from torchflow.scene.paths import LanePath
from torchflow.scene.scene import SceneObject
from torchflow.scene.urban import StreetLayout

__all__ = ["SceneRoad", "lane_trajectory", "read_road"]


@dataclass(frozen=True)
class SceneRoad:
    """A scene file's `[road]`: its layout and the object that carries its mesh."""

    layout: RoadLayout
    object: SceneObject


def read_road(table: Table) -> SceneRoad:
    """`[road]`: layout ("straight", "curve", "t_junction", "x_junction"), its sizes (a junction's
    approach bend too), crosswalks, the buildings' seed, and the road object's name and id."""
    default = RoadLayout()
    kind = table.choice("layout", LAYOUTS, "straight")
    values = {
        key: table.number(key, getattr(default, key), positive=key != "angle_deg" and key != "crosswalk_m")
        for key in ("radius_m", "angle_deg", "lead_m", "corner_m", "crosswalk_m")
    }
    values["bend_deg"] = table.number("bend_deg", default.bend_deg)
    lay = StreetLayout()
    street = table.build(
        "length",
        StreetLayout,
        length=table.number("length", lay.length, positive=True),
        cross_x=table.number("cross_x", lay.cross_x),
        cross_length=table.number("cross_length", lay.cross_length, positive=True),
    )
    crosswalks = table.boolean("crosswalks", False)
    layout = table.build("layout", RoadLayout, kind, street, crosswalks=crosswalks, **values)
    seed = table.integer("seed", 0, minimum=0)
    mesh = table.build("seed", road, layout, seed)
    obj = SceneObject(table.string("name", "road"), mesh, table.integer("id", 0, minimum=0))
    table.finish()
    return SceneRoad(layout, obj)


def lane_trajectory(table: Table, road_table: SceneRoad | None, *, camera: bool) -> LanePath:
    """A trajectory of type "lane": along `route` of the scene's `[road]` at `speed` from `start_m`; a camera
    at `height` (default 1.5 m), an object on the road (0) unless `height` says otherwise."""
    if road_table is None:
        raise table.error("type", 'a type other than "lane" where the file has no [road] table', "lane")
    layout = road_table.layout
    turn = table.choice("route", ROUTES, "straight")
    lane = table.number("lane_m", -layout.street.half_road / 2)
    line = table.build("route", route, layout, turn, lane)
    path = table.build(
        "speed",
        LanePath,
        line,
        table.number("speed", 0.0, minimum=0.0, expected="a speed in m/s >= 0"),
        table.number("start_m", 0.0),
        table.number("height", 1.5 if camera else 0.0),
        table.boolean("reverse", False),
    )
    table.finish()
    return path
