"""Semantic classes: the class table of the class map (`render_pair(..., outputs=("class_id",))`).

Every face of a mesh carries a class (`Mesh.face_class`). The builders label their faces (the street its
road, sidewalks, kerbs and buildings, a vehicle every part of it), scene-file parts take `class = "..."`,
and a face given no class takes its material's (`MATERIAL_CLASSES`). A pixel where no surface is seen is
SKY.

Lane markings are painted in the road texture, not modelled as faces: a pixel whose visible face has
the material `Material.ROAD` and class ROAD is LANE_MARKING where its texture coordinates fall on a
marking of the road texture's layout (`lane_marking`: the dashed centre line and the two edge lines of
`torchflow.scene.textures`, 0.12 m wide), the same bands the texture paints.

The ids are Cityscapes' labelIds and the colours its palette (Cordts et al., "The Cityscapes Dataset for
Semantic Urban Scene Understanding", CVPR 2016; the table of `cityscapesscripts/helpers/labels.py`), so a
class map is a Cityscapes labelIds image: SKY is 23, ROAD 7, CAR 26. Two classes are torchflow's own
choices: LANE_MARKING, which Cityscapes annotates as road, takes id 34 (past Cityscapes' 0..33) and
trainId 19 (past its 0..18); STATIC (Cityscapes' "static", id 4, ignored in training, trainId 255) is a
face of no other class: a box or a mesh file given no class. Scene files also accept "vehicle" for "car"
and "other" for "static" (`CLASS_ALIASES`). The table (`CLASS_TABLE`, `class_table()` for a JSON file)
gives each class its id, trainId, name and colour.
"""

from __future__ import annotations

from enum import IntEnum

import torch

from torchflow.errors import UserError
from torchflow.scene.materials import FACADES, PAINTS, Material
from torchflow.scene.textures import CENTRE_LINE, DASH, EDGE_LINES, LINE_WIDTH, ROAD_TILE_LENGTH, ROAD_WIDTH

__all__ = [
    "CLASS_ALIASES",
    "CLASS_COLOURS",
    "CLASS_NAMES",
    "CLASS_TABLE",
    "IGNORE_TRAIN_ID",
    "MATERIAL_CLASSES",
    "SemanticClass",
    "check_classes",
    "class_palette",
    "class_table",
    "lane_marking",
    "material_classes",
]


class SemanticClass(IntEnum):
    """Class ids of the class map: Cityscapes' labelIds, and LANE_MARKING (34) of torchflow's own."""

    STATIC = 4  # a face of no other class
    ROAD = 7
    SIDEWALK = 8  # kerbs included
    BUILDING = 11
    WALL = 12
    FENCE = 13
    POLE = 17
    TRAFFIC_LIGHT = 19
    TRAFFIC_SIGN = 20
    VEGETATION = 21
    TERRAIN = 22
    SKY = 23
    PERSON = 24
    RIDER = 25
    CAR = 26
    TRUCK = 27
    BUS = 28
    MOTORCYCLE = 32
    BICYCLE = 33
    LANE_MARKING = 34


IGNORE_TRAIN_ID = 255
"""The trainId of a class that training ignores (Cityscapes')."""

CLASS_TABLE: dict[SemanticClass, tuple[int, tuple[int, int, int]]] = {
    SemanticClass.STATIC: (IGNORE_TRAIN_ID, (0, 0, 0)),
    SemanticClass.ROAD: (0, (128, 64, 128)),
    SemanticClass.SIDEWALK: (1, (244, 35, 232)),
    SemanticClass.BUILDING: (2, (70, 70, 70)),
    SemanticClass.WALL: (3, (102, 102, 156)),
    SemanticClass.FENCE: (4, (190, 153, 153)),
    SemanticClass.POLE: (5, (153, 153, 153)),
    SemanticClass.TRAFFIC_LIGHT: (6, (250, 170, 30)),
    SemanticClass.TRAFFIC_SIGN: (7, (220, 220, 0)),
    SemanticClass.VEGETATION: (8, (107, 142, 35)),
    SemanticClass.TERRAIN: (9, (152, 251, 152)),
    SemanticClass.SKY: (10, (70, 130, 180)),
    SemanticClass.PERSON: (11, (220, 20, 60)),
    SemanticClass.RIDER: (12, (255, 0, 0)),
    SemanticClass.CAR: (13, (0, 0, 142)),
    SemanticClass.TRUCK: (14, (0, 0, 70)),
    SemanticClass.BUS: (15, (0, 60, 100)),
    SemanticClass.MOTORCYCLE: (17, (0, 0, 230)),
    SemanticClass.BICYCLE: (18, (119, 11, 32)),
    SemanticClass.LANE_MARKING: (19, (255, 255, 255)),
}
"""Class -> (trainId, (r, g, b) colour): Cityscapes' for all but LANE_MARKING (module docstring)."""

CLASS_COLOURS: dict[SemanticClass, tuple[int, int, int]] = {c: row[1] for c, row in CLASS_TABLE.items()}

CLASS_ALIASES: dict[str, SemanticClass] = {"vehicle": SemanticClass.CAR, "other": SemanticClass.STATIC}
"""Further names scene files accept for a class (the names of earlier releases)."""

CLASS_NAMES: dict[str, SemanticClass] = {**{c.name.lower(): c for c in SemanticClass}, **CLASS_ALIASES}
"""Scene-file class name (the member's name in lower case, or an alias) -> class."""

MATERIAL_CLASSES: dict[Material, SemanticClass] = {
    Material.ROAD: SemanticClass.ROAD,
    Material.ROAD_PLAIN: SemanticClass.ROAD,
    Material.SIDEWALK: SemanticClass.SIDEWALK,
    Material.KERB: SemanticClass.SIDEWALK,
    Material.GLASS: SemanticClass.CAR,
    Material.TYRE: SemanticClass.CAR,
    Material.FOLIAGE: SemanticClass.VEGETATION,
    **{m: SemanticClass.BUILDING for m in FACADES},
    **{m: SemanticClass.CAR for m in PAINTS},
}


def class_table() -> list[dict]:
    """The class table as plain values (for a JSON file), in id order:
    [{"id", "train_id", "name", "colour": [r, g, b]}, ...]."""
    rows = ((c, *CLASS_TABLE[c]) for c in SemanticClass)
    return [{"id": int(c), "train_id": t, "name": c.name.lower(), "colour": list(rgb)} for c, t, rgb in rows]


def class_palette() -> torch.Tensor:
    """(max id + 1, 3) uint8 colour of each class id (black at ids of no class): `palette[class_id]` is the
    colour map of a class map."""
    palette = torch.zeros((max(SemanticClass) + 1, 3), dtype=torch.uint8)
    for c, (_, colour) in CLASS_TABLE.items():
        palette[int(c)] = torch.tensor(colour, dtype=torch.uint8)
    return palette


def material_classes(face_material: torch.Tensor) -> torch.Tensor:
    """(F,) int64 default class of faces of these materials (`MATERIAL_CLASSES`; STATIC for any other id)."""
    table = torch.full((max(Material) + 1,), int(SemanticClass.STATIC), dtype=torch.int64)
    for material, cls in MATERIAL_CLASSES.items():
        table[int(material)] = int(cls)
    known = (face_material >= 0) & (face_material < table.numel())
    looked_up = table.to(face_material.device).index_select(0, torch.where(known, face_material, 0).view(-1))
    return torch.where(known, looked_up.view_as(face_material), int(SemanticClass.STATIC))


def check_classes(face_class: torch.Tensor, num_faces: int) -> torch.Tensor:
    """`face_class` as (F,) int64 after checking its shape and that every entry is a `SemanticClass`."""
    face_class = torch.as_tensor(face_class)
    if face_class.dtype not in (torch.int32, torch.int64) or face_class.shape != (num_faces,):
        raise UserError(
            f"Mesh.face_class must be an integer ({num_faces},) tensor, got {face_class.dtype} "
            f"{tuple(face_class.shape)}"
        )
    face_class = face_class.to(torch.int64)
    ids = torch.tensor(sorted(SemanticClass), dtype=torch.int64, device=face_class.device)
    unknown = face_class[~torch.isin(face_class, ids)]
    if unknown.numel():
        raise UserError(
            f"Mesh.face_class must hold SemanticClass ids ({', '.join(str(int(c)) for c in SemanticClass)}), "
            f"got {sorted(set(unknown.tolist()))[:5]}"
        )
    return face_class


def lane_marking(uv: torch.Tensor) -> torch.Tensor:
    """(...) bool: whether road texture coordinates uv (..., 2), metres, fall on a lane marking.

    The layout of `torchflow.scene.textures.road_texture`, which repeats every 12 m along the road
    (uv[0]) and 7 m across it (uv[1]): the dashed centre line |uv[1] - 3.5| <= 0.06 where uv[0] mod 12 is
    in [0, 3), and the solid edge lines |uv[1] - 0.15| <= 0.06 and |uv[1] - 6.85| <= 0.06.
    """
    along = torch.remainder(uv[..., 0], ROAD_TILE_LENGTH)
    across = torch.remainder(uv[..., 1], ROAD_WIDTH)
    half = LINE_WIDTH / 2
    marked = ((across - CENTRE_LINE).abs() <= half) & (along < DASH)
    for edge in EDGE_LINES:
        marked |= (across - edge).abs() <= half
    return marked
