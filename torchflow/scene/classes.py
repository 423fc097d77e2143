"""Semantic classes: the class table of the class map (`render_pair(..., outputs=("class_id",))`).

Every face of a mesh carries a class (`Mesh.face_class`). The builders label their faces (the street its
road, sidewalks, kerbs and buildings, a vehicle every part of it), scene-file parts take `class = "..."`,
and a face given no class takes its material's (`MATERIAL_CLASSES`). A pixel where no surface is seen is
SKY.

Lane markings are painted in the road texture, not modelled as faces: a pixel whose visible face has
the material `Material.ROAD` and class ROAD is LANE_MARKING where its texture coordinates fall on a
marking of the road texture's layout (`lane_marking`: the dashed centre line and the two edge lines of
`torchflow.scene.textures`, 0.12 m wide), the same bands the texture paints.

The table (`CLASS_TABLE`, `class_table()` for a JSON file) gives each class an id, a name and a colour;
the colours follow the Cityscapes palette (Cordts et al., CVPR 2016) where Cityscapes has the class.
"""

from __future__ import annotations

from enum import IntEnum

import torch

from torchflow.errors import UserError
from torchflow.scene.materials import FACADES, PAINTS, Material
from torchflow.scene.textures import CENTRE_LINE, DASH, EDGE_LINES, LINE_WIDTH, ROAD_TILE_LENGTH, ROAD_WIDTH

__all__ = [
    "CLASS_COLOURS",
    "CLASS_NAMES",
    "MATERIAL_CLASSES",
    "SemanticClass",
    "check_classes",
    "class_table",
    "lane_marking",
    "material_classes",
]


class SemanticClass(IntEnum):
    """Class ids of the class map."""

    SKY = 0
    ROAD = 1
    LANE_MARKING = 2
    SIDEWALK = 3  # kerbs included
    BUILDING = 4
    VEHICLE = 5
    OTHER = 6


CLASS_NAMES: dict[str, SemanticClass] = {c.name.lower(): c for c in SemanticClass}

CLASS_COLOURS: dict[SemanticClass, tuple[int, int, int]] = {
    SemanticClass.SKY: (70, 130, 180),
    SemanticClass.ROAD: (128, 64, 128),
    SemanticClass.LANE_MARKING: (255, 255, 255),
    SemanticClass.SIDEWALK: (244, 35, 232),
    SemanticClass.BUILDING: (70, 70, 70),
    SemanticClass.VEHICLE: (0, 0, 142),
    SemanticClass.OTHER: (111, 74, 0),
}

MATERIAL_CLASSES: dict[Material, SemanticClass] = {
    Material.ROAD: SemanticClass.ROAD,
    Material.ROAD_PLAIN: SemanticClass.ROAD,
    Material.SIDEWALK: SemanticClass.SIDEWALK,
    Material.KERB: SemanticClass.SIDEWALK,
    Material.GLASS: SemanticClass.VEHICLE,
    Material.TYRE: SemanticClass.VEHICLE,
    **{m: SemanticClass.BUILDING for m in FACADES},
    **{m: SemanticClass.VEHICLE for m in PAINTS},
}


def class_table() -> list[dict]:
    """The class table as plain values (for a JSON file): [{"id", "name", "colour": [r, g, b]}, ...]."""
    return [{"id": int(c), "name": c.name.lower(), "colour": list(CLASS_COLOURS[c])} for c in SemanticClass]


def material_classes(face_material: torch.Tensor) -> torch.Tensor:
    """(F,) int64 default class of faces of these materials (`MATERIAL_CLASSES`; OTHER for any other id)."""
    table = torch.full((max(Material) + 1,), int(SemanticClass.OTHER), dtype=torch.int64)
    for material, cls in MATERIAL_CLASSES.items():
        table[int(material)] = int(cls)
    known = (face_material >= 0) & (face_material < table.numel())
    looked_up = table.to(face_material.device).index_select(0, torch.where(known, face_material, 0).view(-1))
    return torch.where(known, looked_up.view_as(face_material), int(SemanticClass.OTHER))


def check_classes(face_class: torch.Tensor, num_faces: int) -> torch.Tensor:
    """`face_class` as (F,) int64 after checking its shape and that every entry is a `SemanticClass`."""
    face_class = torch.as_tensor(face_class)
    if face_class.dtype not in (torch.int32, torch.int64) or face_class.shape != (num_faces,):
        raise UserError(
            f"Mesh.face_class must be an integer ({num_faces},) tensor, got {face_class.dtype} "
            f"{tuple(face_class.shape)}"
        )
    face_class = face_class.to(torch.int64)
    if face_class.numel() and (int(face_class.min()) < 0 or int(face_class.max()) > max(SemanticClass)):
        raise UserError(
            f"Mesh.face_class must hold SemanticClass ids 0..{int(max(SemanticClass))}, got "
            f"{int(face_class.min())}..{int(face_class.max())}"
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
