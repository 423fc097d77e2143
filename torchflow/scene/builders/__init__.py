"""Procedural builders of street content, each returning a `torchflow.scene.mesh.Mesh` in its own object
frame (ISO 8855: x forward, y left, z up, metres; base at z = 0): street furniture and trees
(`furniture`), on the closed shapes of `shapes`; vehicles with rolling wheels (`vehicles`: `car`, `van`,
`bus`, `truck`, each a `Vehicle`); street layouts in `torchflow.scene.builders.roads` (straight, curve, T
and X junctions, crosswalks; import it from there) on the pieces of `road_pieces`. Pedestrians (`people`,
on the skinned body of `body`) and cyclists (`cyclists`) are whole skinned `SceneObject`s; import them
from their modules."""

from torchflow.scene.builders.furniture import (
    bench,
    bin,
    fence,
    pole,
    street_light,
    traffic_light,
    traffic_sign,
    tree,
)
from torchflow.scene.builders.vehicles import Vehicle, bus, car, truck, van

__all__ = ["Vehicle", "bench", "bin", "bus", "car", "fence", "pole", "street_light", "traffic_light",
           "traffic_sign", "tree", "truck", "van"]  # fmt: skip
