"""Procedural builders of street content, each returning a `torchflow.scene.mesh.Mesh` in its own object
frame (ISO 8855: x forward, y left, z up, metres; base at z = 0): street furniture and trees
(`furniture`), on the closed shapes of `shapes`; street layouts in `torchflow.scene.builders.roads`
(straight, curve, T and X junctions, crosswalks; import it from there) on the pieces of `road_pieces`."""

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

__all__ = ["bench", "bin", "fence", "pole", "street_light", "traffic_light", "traffic_sign", "tree"]
