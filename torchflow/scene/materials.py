"""Material ids of the procedural scenes; image formation (textures, colours) is keyed on them."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["FACADES", "PAINTS", "Material"]


class Material(IntEnum):
    """Surface kinds of the urban scenario."""

    ROAD = 0
    SIDEWALK = 1
    KERB = 2
    FACADE = 3
    PAINT = 4
    GLASS = 5
    TYRE = 6
    ROAD_PLAIN = 7  # asphalt without lane markings (the cross road)
    FACADE_2 = 8  # further facade and paint variants, so that neighbouring buildings and cars differ
    FACADE_3 = 9
    FACADE_4 = 10
    PAINT_2 = 11
    FOLIAGE = 12  # leaves: the canopies of trees


FACADES = (Material.FACADE, Material.FACADE_2, Material.FACADE_3, Material.FACADE_4)
PAINTS = (Material.PAINT, Material.PAINT_2)
